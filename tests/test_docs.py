"""The documentation site builds in strict mode (broken links, missing figures, bad docstring
references all fail), and the README shows the paper's three examples."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_docs_site_builds_in_strict_mode(tmp_path):
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert (tmp_path / "site" / "api" / "index.html").read_text().count("jaxstrip.solve") >= 1


def test_readme_shows_the_three_examples():
    text = (ROOT / "README.md").read_text()
    for name in ("planar", "spatial", "curved"):
        ref = f"docs/figures/example_{name}.png"
        assert ref in text, ref
        assert (ROOT / ref).stat().st_size > 10_000

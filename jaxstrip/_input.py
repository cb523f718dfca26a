"""Input checks that need no JAX: the exception for bad scenes, the reading of scene files and the
limits of the result files (the command line reports these errors before it loads JAX)."""

__all__ = ["InvalidSceneError", "read_scene_document", "MIN_SAMPLES"]

#: The fewest arc-length samples a result file holds.
MIN_SAMPLES = 101


class InvalidSceneError(ValueError):
    """A scene that cannot describe a physical strip; the message says what to change."""


def read_scene_document(path: str) -> dict:
    """The parsed TOML document of a scene file.  Raises InvalidSceneError (one line, prefixed with
    the path) for a file that is not UTF-8 or not TOML; FileNotFoundError / OSError when the file
    cannot be read."""
    import tomllib

    with open(path, "rb") as f:
        raw = f.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InvalidSceneError(f"{path}: not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = " ".join(str(e).split())
        raise InvalidSceneError(f"{path}: malformed TOML: {msg}") from None

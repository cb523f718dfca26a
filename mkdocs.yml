site_name: jaxstrip
site_description: Static equilibria of thin developable elastic strips, in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Tutorials:
      - A first solve and a sweep: tutorial.md
      - Gradients and inverse design: inverse_design.md
      - Gravity, free ends, point forces and clips: loads.md
  - The model: model.md
  - Choosing a method and a discretisation: choosing.md
  - Results:
      - The paper's examples: results.md
      - Convergence study: convergence.md
      - Graded knots: graded_knots.md
      - Speed benchmark: benchmark.md
      - Work–precision against IPOPT: work_precision.md
      - Width sweeps: width_sweep.md
      - What the automatic model choices save: model_selection.md
      - Paths and snap-through: paths.md
      - Stability maps: stability_map.md
      - Twist map: twist_map.md
      - Two branches: branches.md
  - API reference: api.md
  - Dependencies: dependencies.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 3
            docstring_style: google
            merge_init_into_class: true
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

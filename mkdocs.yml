# The documentation site: `pip install ".[docs]" && mkdocs build --strict` (or `mkdocs serve`).
# The README is the front door; these pages hold the rest, and api.md is generated from
# the docstrings by mkdocstrings.
site_name: nbt-envs
site_description: MuJoCo benchmark environments for Next Best Touch
docs_dir: docs
theme:
  name: readthedocs
# The records (docs/results/*.md) are held verbatim in the pages' record blocks
# (python -m baselines.record README.md docs/*.md); they are not pages themselves.
exclude_docs: |
  results/
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Your own agent: evaluate.md
  - The environments: environments.md
  - RL libraries: clients.md
  - "The NBT agent and the papers' results": nbt.md
  - Planning beyond one touch: planning.md
  - "The mug's handle at any angle": mug-yaw.md
  - Comparators and the benchmark: comparators.md
  - "Does the model keep the truth?": diagnostics.md
  - Reliability: reliability.md
  - Using the physics layer: physics.md
  - Design notes: design.md
  - Speed: speed.md
  - Layout: layout.md
  - Architecture: architecture.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
markdown_extensions:
  - toc:
      permalink: true

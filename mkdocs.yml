site_name: adaptive_rb
site_description: Robust adaptive joint-space control of any URDF robot, built on Pinocchio
repo_url: https://github.com/adaptive-rb/adaptive_rb
docs_dir: docs
site_dir: site
strict: true
hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Tuning guide: tuning.md
  - Fair comparison: fair_comparison.md
  - To the drive (export, serve): export.md
  - Architecture: architecture.md
  - API reference:
      - Robots and presets: api/model.md
      - Plant and simulation: api/simulation.md
      - Controllers and terms: api/controllers.md
      - Studies and output: api/studies.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
            show_if_no_docstring: false
            filters: ["!^_"]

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
  - Robot presets: presets.md
  - Output and guarantees: output.md
  - Tuning guide: tuning.md
  - Results: results.md
  - Which controller for my robot: which_controller.md
  - Fair comparison: fair_comparison.md
  - ESO composition: eso_compensated.md
  - Robustness: robustness.md
  - Performance: performance.md
  - Algorithms: algorithms.md
  - Exit codes and failures: exit_codes.md
  - Robot-ready defaults: robot_ready.md
  - To the drive (export, serve): export.md
  - Architecture: architecture.md
  - Plant accuracy: plant_accuracy.md
  - Inputs and limits: limits.md
  - API reference:
      - Robots and presets: api/model.md
      - Plant and simulation: api/simulation.md
      - Controllers and terms: api/controllers.md
      - "Gains: scaling and tuning": api/tuning.md
      - Regressor and payload: api/regressor.md
      - Margins and unmodelled effects: api/margins.md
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

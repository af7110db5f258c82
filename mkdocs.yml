site_name: rafnn
site_description: Reproduce, check and extend the RAFNN robot-control result
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/rst_roles.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

extra_css:
  - stylesheets/extra.css

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

not_in_nav: |
  /foxglove-layout.json
  /ci/*

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - User guide: guide.md
  - Findings: findings.md
  - Reference trajectories: trajectories.md
  - Metrics and claims: metrics.md
  - Log schema: log-schema.md
  - Controllers: controllers.md
  - Tuning: tuning.md
  - Plug-ins: plugins.md
  - Report: report.md
  - Performance: performance.md
  - Design notes: design.md
  - Testing: testing.md
  - Reference: reference.md
  - API:
      - api/index.md
      - Controllers: api/controllers.md
      - Simulation: api/sim.md
      - Analysis: api/analysis.md
      - Logs and the run store: api/logs.md
      - Configuration and runs: api/config.md

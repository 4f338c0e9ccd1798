# The locsec docs site: `pip install -e ".[docs]"`, then `mkdocs serve` (or `mkdocs build --strict`,
# as .ci/run does). The pages are docs/**/*.md; docs/ also holds the study scripts and their
# stored results, which are not pages.
site_name: locsec
site_description: Location secrecy by trajectory control
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
exclude_docs: |
  *.py
  *.json
  *.csv
markdown_extensions:
  - admonition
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
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              # The scenario models document their fields as parameters (pydantic).
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 3
validation:
  links:
    anchors: warn
    unrecognized_links: warn
nav:
  - Overview: index.md
  - Guide:
      - Scenario files: guide/scenarios.md
      - Command line: guide/cli.md
      - Sensor models and other networks: guide/sensing.md
      - Nodes known only roughly: guide/uncertain.md
      - Safety: guide/safety.md
      - Robots: guide/robots.md
      - Gymnasium: guide/gymnasium.md
      - Maps and animations: guide/maps.md
      - Labelled results and Stone Soup: guide/labelled.md
  - Reference: reference.md
  - Results:
      - The letter's case study: results/letter.md
      - The adversary's real error: results/real-error.md
      - The bound of what is possible: results/bound.md
      - A secrecy target at alpha's price: results/target.md
      - Controllers that beat the letter's: results/controllers.md
      - Particle count: results/convergence.md
      - Sensor models: results/sensing.md
      - Uncertain nodes: results/uncertain.md
      - Safety: results/safety.md
  - The model: model.md
  - Reliability: reliability.md
  - Performance: performance.md
  - Development: development.md
  - Python API: api.md

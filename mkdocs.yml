# The documentation site: `docs/build.sh` (executes the tutorial notebooks that changed, then
# `mkdocs build --strict`) writes it into site/; open site/index.html.
site_name: hev-ems
site_description: >-
  Optimal energy management of hybrid electric vehicles: backward quasi-static models,
  DP / ECMS / rule-based / optimal-control strategies, forward validation, tutorials.
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false  # site/ opens from the file system (file://.../site/index.html) as well as served

exclude_docs: |
  /build.sh
  /*.py
  /tutorials/*.tmp

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: teal
      accent: deep orange
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      primary: teal
      accent: deep orange
      toggle:
        icon: material/weather-sunny
        name: Light mode

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

extra_javascript:
  - js/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
extra_css:
  - css/extra.css

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: false          # docs/execute_notebooks.py has executed them (with outputs) into docs/tutorials/
      include_source: true    # a download button for the executed notebook
      ignore_h1_titles: true  # the nav gives the title
      cache: false            # converting the five notebooks costs about 4 s; no .cache/ folder in the repository
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - docs/griffe_sphinx_markup.py:SphinxMarkup
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            line_length: 100
            show_source: false
            docstring_section_style: list

nav:
  - Home: index.md
  - User guide:
      - Concepts: guide/concepts.md
      - How the strategies work: guide/strategies.md
      - Adding a vehicle: guide/vehicles.md
      - Adding a component: guide/components.md
      - The notebooks in a course: guide/teaching.md
      - The lab in the browser: guide/lab.md
  - Tutorials:
      - tutorials/index.md
      - 1. The backward model: tutorials/01_backward_model.ipynb
      - 2. Dynamic programming: tutorials/02_dynamic_programming.ipynb
      - 3. ECMS: tutorials/03_ecms.ipynb
      - 4. Thermostat, rules, SOC correction: tutorials/04_thermostat_and_rules.ipynb
      - 5. Forward validation: tutorials/05_forward_validation.ipynb
  - Results:
      - Fuel of every strategy: results.md
      - Measurements behind the defaults: defaults.md
      - Physics review: physics.md
  - API reference:
      - api/index.md
      - Problems and results: api/problem.md
      - Dynamic programming: api/dp.md
      - ECMS: api/ecms.md
      - Thermostat and rules: api/rules.md
      - Optimal control: api/ocp.md
      - Validation: api/validation.md
      - Studies: api/studies.md
      - Vehicles and models: api/models.md
      - Components: api/components.md
      - Drive cycles: api/cycles.md

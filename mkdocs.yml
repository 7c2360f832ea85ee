site_name: fadnet_nas
site_description: FADNet++ stereo networks as declarative specs — build, measure, search, train, deploy.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    scheme: default
    primary: indigo

nav:
  - Home: index.md
  - Installing: install.md
  - Tutorial: tutorial.md
  - User guide:
      - Specs and search spaces: guide/specs.md
      - Searching: guide/search.md
      - The supernet: guide/supernet.md
      - Devices and latency: guide/devices.md
      - Training: guide/training.md
      - Data sets: guide/data.md
      - Evaluating and predicting: guide/evaluate.md
      - Deploying: guide/deploy.md
      - What is guaranteed: guide/reliability.md
      - Layout of the code: guide/layout.md
  - Reference:
      - Commands: reference/commands.md
      - API:
          - reference/api/index.md
          - fadnet_nas: reference/api/fadnet_nas.md
          - fadnet_nas.spec: reference/api/spec.md
          - fadnet_nas.model: reference/api/model.md
          - fadnet_nas.data: reference/api/data.md
          - fadnet_nas.training: reference/api/training.md
          - fadnet_nas.evaluation: reference/api/evaluation.md
          - fadnet_nas.cost: reference/api/cost.md
          - fadnet_nas.search: reference/api/search.md
          - fadnet_nas.supernet: reference/api/supernet.md
          - fadnet_nas.deploy: reference/api/deploy.md
          - fadnet_nas.files: reference/api/files.md
          - fadnet_nas.errors: reference/api/errors.md
          - fadnet_nas.cli: reference/api/cli.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md

extra_css:
  - stylesheets/extra.css

# the command reference is written from the argparse parsers while the site builds
hooks:
  - docs/hooks/commands.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details
  # benchmarks/README.md and CHANGELOG.md are pages of the site without a second copy
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            filters: public
            show_if_no_docstring: false
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: false
            heading_level: 2
            # the docstrings are written with reST roles and doctest blocks; this renders them as Markdown
            extensions:
              - docs/hooks/griffe_rst.py:RestToMarkdown

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

# the hooks and the griffe extension are code, not pages
exclude_docs: |
  hooks/

site_name: musclegait
site_description: Optimize muscle-driven 3D SimBiCon biped walking controllers with CMA-ES or random search; every rollout logged to HDF5.
docs_dir: docs
site_dir: site
strict: true
repo_name: musclegait
copyright: GPL-3.0-or-later; the gait and biped files carry SimBiCon 1.5 figures

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-4, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-7, name: Light mode}

markdown_extensions:
  - admonition
  - attr_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - User guide:
      - Gaits and simulation: simulate.md
      - Controllers: controllers.md
      - Engines: engines.md
      - Muscles: muscles.md
      - Experiments: experiments.md
      - Scenarios: scenarios.md
      - Energetics: energetics.md
      - Against human walking: compare.md
      - Run files: run-files.md
      - Web browser: serve.md
      - OpenSim: opensim.md
      - A person's own body: import-osim.md
      - Performance: bench.md
  - Architecture:
      - Overview: architecture.md
      - Contracts: CONTRACTS.md
      - SimBiCon notes: simbicon.md
  - How-to:
      - Add an objective term: howto/objective-term.md
      - Add a failure criterion: howto/failure-criterion.md
      - Add a parameter group: howto/parameter-group.md
      - Add a muscle set: howto/muscle-set.md
      - Add a command: howto/command.md
  - API reference:
      - api/index.md
      - gaits: api/gaits.md
      - simkit: api/simkit.md
      - storage: api/storage.md
      - optimize: api/optimize.md

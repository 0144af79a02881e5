# `make docs` builds this site into site/ (mkdocs build --strict); CI runs it. No plugin fetches anything.
site_name: relight
site_description: Relight a human face from a single photograph (Wang et al., PAMI 2009)
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false          # no Google Fonts: the site works offline
  features:
    - navigation.sections
    - content.code.copy

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    not_found: warn
    omitted_files: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - pymdownx.superfences

hooks:
  - mkdocs_hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true
            separate_signature: true
            signature_crossrefs: false

nav:
  - Home: index.md
  - Command line: cli.md
  - Batches: batches.md
  - Desktop app: app.md
  - How it works:
      - Decompose and relight: library.md
      - MRF refinement: mrf.md
      - Relight modes: relight-modes.md
      - The person scope: person-scope.md
      - Large photos: large-photos.md
      - How the model is built: model-build.md
  - Results: results.md
  - Known limitations: limitations.md
  - Development: development.md
  - Data sources and terms: data.md
  - API reference:
      - api/index.md
      - solver: api/solver.md
      - solver.sh: api/sh.md
      - solver.landmarks: api/landmarks.md
      - solver.fit: api/fit.md
      - solver.raster: api/raster.md
      - solver.shbmm: api/shbmm.md
      - solver.mrf: api/mrf.md
      - solver.decompose: api/decompose.md
      - solver.decomposition: api/decomposition.md
      - solver.relight: api/relight.md
      - solver.lighting: api/lighting.md
      - solver.person: api/person.md
      - solver.segment: api/segment.md
      - solver.working: api/working.md
      - solver.io: api/io.md
      - solver.presets: api/presets.md
      - solver.errors: api/errors.md
      - solver.synthetic: api/synthetic.md
      - solver.model: api/model.md

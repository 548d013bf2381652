site_name: spil
site_description: Structured-prediction imitation learning for robots
repo_name: spil
docs_dir: docs
site_dir: site
strict: true
validation:
  anchors: warn
  unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments:
      - envs/index.md
      - KUKA writing: envs/kuka-writing.md
      - KUKA polishing: envs/kuka-polishing.md
      - iCub sequencing: envs/icub-sequencing.md
      - iCub sequencing, varied: envs/icub-sequencing-varied.md
      - Varied and goal ids (RL benchmark): envs/rl-benchmark.md
      - Via-point goals: envs/kuka-via-point.md
      - Disturbances: envs/kuka-disturbed.md
  - Guides:
      - Imitation: guides/imitation.md
      - Adaptation: guides/adaptation.md
      - Manifolds: guides/manifolds.md
      - DMP and CDMP: guides/dmp.md
      - Policy search: guides/policy-search.md
      - Sweeps on Ray: guides/sweeps.md
  - Benchmarks:
      - benchmarks/index.md
      - Imitation (Table 9.1): benchmarks/imitation.md
      - All 30 LASA shapes: benchmarks/lasa.md
      - Adaptation (Figures 9.2, 9.3): benchmarks/adaptation.md
      - Manifolds (Figure 9.4): benchmarks/manifolds.md
      - DMP vs CDMP (Figure 11.3): benchmarks/cdmp.md
      - Environments: benchmarks/envs.md
      - "RL: what the prior buys": benchmarks/rl.md
      - Policy search (Figure 10.6): benchmarks/policy-search.md
      - Bad input: benchmarks/bad-input.md
  - Decisions: decisions.md
  - Contributing: contributing.md
  - API reference:
      - reference/index.md
      - spil.imitation: reference/imitation.md
      - spil.imitation.adaptation: reference/adaptation.md
      - spil.imitation.manifolds: reference/manifolds.md
      - spil.imitation.dmp: reference/dmp.md
      - spil.imitation.baselines: reference/baselines.md
      - spil.envs: reference/envs.md
      - spil.envs.kuka: reference/envs-kuka.md
      - spil.envs.icub: reference/envs-icub.md
      - spil.policy_search: reference/policy-search.md
      - spil.io: reference/io.md

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo

# Numbers on the benchmark pages are placeholders filled from results/*.json at build time
# (scripts/build_docs_tables.py); an unknown file or key fails the build.
hooks:
  - docs/hooks/results.py

exclude_docs: |
  hooks/

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            merge_init_into_class: true
            show_submodules: false

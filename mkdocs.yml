site_name: dcmrl
site_description: Meta-RL with skills and Gaussian task contexts (DCMRL, AAAI 2024) on Gymnasium, Gymnasium-Robotics and Minari
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  nav:
    omitted_files: info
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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            heading_level: 3
            show_if_no_docstring: false
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments and task families: envs.md
  - Datasets: datasets.md
  - The pipeline: pipeline.md
  - Methods:
      - methods/index.md
      - DCMRL: methods/dcmrl.md
      - SiMPL: methods/simpl.md
      - SPiRL: methods/spirl.md
      - SAC: methods/sac.md
      - PEARL: methods/pearl.md
      - PEARL-ft: methods/pearl-ft.md
      - MTRL: methods/mtrl.md
  - Fidelity to the papers: fidelity.md
  - Experiments: experiments.md
  - Results:
      - results/README.md
      - maze-evidence: results/maze-evidence/README.md
      - maze-evidence-v1: results/maze-evidence-v1/README.md
      - kitchen-evidence: results/kitchen-evidence/README.md
      - kitchen-evidence-v1: results/kitchen-evidence-v1/README.md
      - kitchen-quick: results/kitchen-quick/README.md
      - kitchen-skills: results/kitchen-skills/README.md
      - pearl-sanity: results/pearl-sanity/README.md
      - maze-quick: results/maze-quick/README.md
      - maze-scaling: results/maze-scaling/README.md
      - maze-epochs: results/maze-epochs/README.md
  - Performance: performance.md
  - Notes:
      - notes/index.md
      - Executing the GQ-VAE codes: notes/2026-12-14-gqvae-executed-codes.md
      - PEARL sanity designs: notes/2026-12-15-pearl-sanity-designs.md
      - MTRL on the quick maze: notes/2026-12-15-mtrl-quick-maze.md
      - Kitchen runs on earlier skills: notes/2026-12-15-kitchen-earlier-skills.md
      - Kitchen skill beta rounds: notes/2026-12-19-kitchen-skill-beta-rounds.md
      - Meta update roofline: notes/2026-12-15-meta-update-roofline.md
      - Evidence on two cores: notes/2026-12-22-evidence-on-two-cores.md
      - The context does not transfer: notes/2026-12-22-frozen-context.md
      - The quick preset's epochs: notes/2026-12-22-quick-preset-epochs.md
      - SiMPL + clip at 300 epochs: notes/2026-12-25-simpl-clip-300.md
      - The goal-forcing control: notes/2026-12-25-goal-forcing-control.md
  - Architecture: architecture.md
  - Contributing: contributing.md
  - API reference: api.md
  - Changelog: changelog.md

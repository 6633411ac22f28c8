name: kitchen-evidence
description: >-
  kitchen-quick with three seeds: the same quick presets, dataset, skills and 3 target orderings,
  every method meta-trained / trained with seeds 0, 1 and 2 (9 runs per method), so that the
  intervals can tell the methods apart. Its seed-0 stages are kitchen-quick's (same configuration,
  same folders: run it into kitchen-quick's output folder to reuse them). Seeds 1 and 2 took 5756 s
  on the 2-core CPU with --workers 2 for SAC, SPiRL, SiMPL, DCMRL and MTRL, then 645 s for PEARL and
  PEARL-ft.
domain: kitchen
preset: quick
dataset: {episodes: 600, seed: 0}
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2]
seeds: [0, 1, 2]
episodes: 20
condition_episodes: 5
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]

name: kitchen-evidence
description: >-
  kitchen-quick with three seeds: the same quick presets, dataset, skills and 3 target orderings,
  every method meta-trained / trained with seeds 0, 1 and 2 (9 runs per method), so that the
  intervals can tell the methods apart. Its seed-0 stages are kitchen-quick's (same configuration,
  same folders: run it into kitchen-quick's output folder to reuse them). On the 2-core CPU with
  --workers 2: SPiRL, SiMPL, DCMRL and MTRL x 3 seeds on the quick skills of the time (beta 1e-4,
  240 epochs) 4873 s; SAC (seeds 1-2,
  with the four on the skills before) within 5756 s; PEARL and PEARL-ft seeds 1-2 645 s.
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

name: kitchen-quick
description: >-
  CPU-sized kitchen comparison (quick presets) on 3 target orderings and 1 seed, from the default
  600-episode scripted-expert dataset (the size of the papers' human dataset). Measured on a shared
  2-core CPU: dataset 162 s (2 workers), skills (400 epochs) 2850 s, SiMPL / DCMRL meta-training
  1993 s / 2159 s side by side, PEARL 257 s, MTRL 230 s, trials 13 s (PEARL) to 54 s (SAC).
domain: kitchen
preset: quick
dataset: {episodes: 600, seed: 0}
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2]
seeds: [0]
episodes: 20
condition_episodes: 5
methods: [sac, spirl, simpl, dcmrl, pearl, pearl-ft, mtrl]

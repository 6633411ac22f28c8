name: kitchen-quick
description: >-
  CPU-sized kitchen comparison (quick presets) on 3 target orderings and 1 seed, from the default
  600-episode scripted-expert dataset (the size of the papers' human dataset). With the earlier
  100-episode dataset the stage times added up to 66 min (33 min of wall time with --workers 2
  --cpus-per-trial 1) on a shared 2-core CPU.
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

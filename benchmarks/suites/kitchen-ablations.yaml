name: kitchen-ablations
description: DCMRL ablations on the kitchen - without the contrastive loss, without GQ-VAE, VQ codes instead of Gaussian codes, executing the matched codes, and codebook sizes 8 to 128.
domain: kitchen
preset: paper
dataset: {episodes: 600, seed: 0}
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0, 1, 2, 3, 4]
episodes: 200
condition_episodes: 20
methods:
  - dcmrl
  - {name: dcmrl-no-contrastive, method: dcmrl, args: [--no-contrastive]}
  - {name: dcmrl-no-gqvae, method: dcmrl, args: [--no-gqvae]}
  - {name: dcmrl-vq, method: dcmrl, args: [--quantizer, vq]}
  - {name: dcmrl-execute-codes, method: dcmrl, args: [--execute-codes]}
  - {name: dcmrl-codes-8, method: dcmrl, args: [--context-codes, "8", --skill-codes, "8"]}
  - {name: dcmrl-codes-32, method: dcmrl, args: [--context-codes, "32", --skill-codes, "32"]}
  - {name: dcmrl-codes-64, method: dcmrl, args: [--context-codes, "64", --skill-codes, "64"]}
  - {name: dcmrl-codes-128, method: dcmrl, args: [--context-codes, "128", --skill-codes, "128"]}

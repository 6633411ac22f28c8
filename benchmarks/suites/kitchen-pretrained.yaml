name: kitchen-pretrained
description: >-
  The kitchen side of the demo: the pretrained DCMRL meta-learner shipped with the package
  (pretrained:kitchen-dcmrl; quick preset, meta-trained on the 23 training orderings, meta seed 0 of
  kitchen-evidence, on the shipped quick kitchen skills pretrained:kitchen-skills) adapted to the 3
  target orderings of kitchen-evidence (5 conditioning + 15 fine-tuning episodes) beside SPiRL on
  the same skills. No training stage: a few minutes on 2 cores. One seed - a demonstration, not
  evidence (see kitchen-evidence).
domain: kitchen
preset: quick
dataset: {episodes: 600, seed: 0}  # unused: the skills are shipped
skills: pretrained:kitchen-skills
meta_train_env: DCMRLKitchen-train-v0
target_env: DCMRLKitchen-target-v0
tasks: [0, 1, 2]
seeds: [0]
episodes: 20
condition_episodes: 5
methods:
  - {name: dcmrl, method: dcmrl, meta: pretrained:kitchen-dcmrl}
  - spirl

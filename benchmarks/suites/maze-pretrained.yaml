name: maze-pretrained
description: >-
  The README's main job - the pretrained DCMRL and SiMPL meta-learners shipped with the package
  (pretrained:maze-dcmrl: today's quick preset, meta-trained on the 40-task family for 300 epochs,
  meta seed 0 of maze-epochs; pretrained:maze-simpl: SiMPL on the quick preset before the
  maze-scaling study, 100 epochs) adapted to two target tasks (20 conditioning + 20 fine-tuning episodes) beside SPiRL on the
  pretrained skills and SAC from scratch (10 episodes: its 2000-step episodes are the slow part).
  No training stage: a few minutes on 2 cores. One seed - a demonstration, not evidence (see
  maze-evidence).
domain: maze
preset: quick
dataset: {preset: quick, seed: 0}  # unused: the skills are shipped
skills: pretrained:maze-skills
meta_train_env: DCMRLMaze-train-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 2]
seeds: [0]
episodes: 40
condition_episodes: 20
methods:
  - {name: dcmrl, method: dcmrl, meta: pretrained:maze-dcmrl}
  - {name: simpl, method: simpl, meta: pretrained:maze-simpl}
  - spirl
  - {name: sac, method: sac, tasks: [0], episodes: 10}

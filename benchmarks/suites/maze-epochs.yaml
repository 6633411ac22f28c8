name: maze-epochs
description: >-
  Issue #28, after the frozen-context check: does longer meta-training make the inferred context
  carry over to the target goals? maze-evidence's quick presets (posterior sets of 1024 of a
  4000-transition encoder buffer; DCMRL with goal forcing) with 200 meta-training epochs instead of
  100, DCMRL and SiMPL + clip, meta seed 0 (DCMRL at 200 and 300 epochs: seeds 0 and 1), adapted to the 10 target tasks (20 conditioning + 80
  fine-tuning episodes). The 200-epoch meta-trainings of the first report were made by continuing
  maze-evidence's seed-0 100-epoch runs exactly (dcmrl meta-train --resume --epochs 200; the
  checkpoint holds every RNG state and buffer) and adopted as this suite's meta stages, the
  300-epoch one by continuing the 200-epoch one the same way; a fresh run of this suite trains
  them from scratch. (The quick preset has meta-trained 300 epochs since this study.)
domain: maze
preset: quick
dataset: {preset: quick, seed: 0}  # unused: the skills are shipped
skills: pretrained:maze-skills
meta_train_env: DCMRLMaze-train-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0]
episodes: 100
condition_episodes: 20
methods:
  - {name: dcmrl-e200, method: dcmrl, args: [--epochs, "200"], seeds: [0, 1]}
  - {name: simpl-clip-e200, method: simpl, args: [--epochs, "200", --critic-clips-skills]}
  - {name: dcmrl-e300, method: dcmrl, args: [--epochs, "300"], seeds: [0, 1]}

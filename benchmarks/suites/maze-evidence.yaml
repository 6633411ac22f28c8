name: maze-evidence
description: >-
  The project's main maze result. Quick presets (issue #28's compute study chose them): posterior sets
  of 1024 of a 4000-transition encoder buffer, 300 meta-training epochs (~2 CPU-h a meta-training;
  maze-epochs: the cheapest of 100 / 200 / 300 to meet issue #28's aims for DCMRL) and, for
  DCMRL, the public code's goal-transition forcing. SiMPL, SiMPL + clip and DCMRL meta-trained on the
  paper's 40-task family (3 meta-training seeds), each adapted to all 10 target tasks (20 conditioning
  + 80 fine-tuning episodes); SPiRL, MTRL and PEARL on the 10 tasks x 3 seeds; SAC and PEARL-ft on 3
  tasks x 1 seed (the papers put SAC near zero). Every method on the shipped quick-preset skills
  (pretrained:maze-skills, made by this suite's skills stage). Stages run seed by seed, so a partial
  run has whole groups.
domain: maze
preset: quick
dataset: {preset: quick, seed: 0}  # unused: the skills are shipped
skills: pretrained:maze-skills
meta_train_env: DCMRLMaze-train-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0, 1, 2]
episodes: 100
condition_episodes: 20
methods:
  - dcmrl
  - simpl
  # the control for DCMRL's one extra setting: SiMPL with the critic on the executed (clipped) skill
  - {name: simpl-clip, method: simpl, args: [--critic-clips-skills]}
  # the control for DCMRL's goal forcing (maze-scaling: the forcing, not DCMRL's additions, made the
  # context steer): SiMPL + clip with the same forcing (SiMPL's code has none; config.json then
  # records method "dcmrl", the suite name says what it is)
  - {name: simpl-clip-goal, method: simpl, args: [--critic-clips-skills, --set, goal_forcing=true]}
  - spirl
  - {name: sac, method: sac, tasks: [0, 1, 2], seeds: [0]}
  # the paper's other baselines: MTRL and PEARL on the 10 tasks x 3 seeds, as the meta-learners;
  # PEARL-ft, which fine-tunes primitive actions as SAC does, on SAC's 3 tasks x 1 seed
  - {name: mtrl, method: mtrl}
  - {name: pearl, method: pearl}
  - {name: pearl-ft, method: pearl-ft, tasks: [0, 1, 2], seeds: [0]}

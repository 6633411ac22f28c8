name: maze-scaling
description: >-
  The compute study of issue #28: does the inferred context steer with more of the budget spent
  where SiMPL's reference code spends it, and how much would it need? SiMPL + clip and DCMRL
  meta-trained on the paper's 40-task family (meta seed 0) at four settings that add compute step by
  step: the quick preset (posterior sets of 256 from a 2000-transition encoder buffer, 100 updates an
  epoch, 100 epochs); "sets" (posterior sets of 1024 from a 4000-transition buffer, so that most sets
  hold a rewarded transition); "sets-x3" (the same with 300 updates an epoch, a reuse rate about 3x
  the quick preset's); "sets-x3-200ep" (and 200 epochs). Two more, chosen from the first runs'
  diagnostics (a critic batch of 256 transitions per task held a rewarded transition about one time in
  six, and the encoder learns only through the critic): "sets-b1024" (the reference's 1024 transitions
  per task in each update) and, for DCMRL, "sets-goal" (its public code's goal-transition forcing: one
  stored goal-reaching transition in every task's batch). Each meta-training records its CPU time
  (progress.csv cpu_s) and the context diagnostics; each is adapted to the 10 target tasks (20
  conditioning + 80 fine-tuning episodes, adaptation seed 0). The report is
  python -m benchmarks.diagnostics.scaling (docs/results/maze-scaling/).
domain: maze
# every setting spells out its sizes: the study ran from commit c19f99a where `quick` was the preset before
# the study chose the current one (posterior sets 256 of 2000, warm-up 512, no goal forcing), so that
# this file reproduces the same meta-trainings on any later quick preset (the stage keys differ); its
# trials ran with the adaptation preset of the time, whose fine-tuning buffer started empty (the
# quick maze preset now starts it with the conditioning transitions: docs/fidelity.md)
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
  - {name: simpl-clip-q, method: simpl, args: [--epochs, "100", --critic-clips-skills,
      --set, posterior_transitions=256, --set, encoder_buffer=2000, --set, warmup_encoder_transitions=512]}
  - {name: simpl-clip-sets, method: simpl, args: [--epochs, "100", --critic-clips-skills,
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024]}
  - {name: dcmrl-q, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=256, --set, encoder_buffer=2000, --set, warmup_encoder_transitions=512, --set, goal_forcing=false]}
  - {name: dcmrl-sets, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024, --set, goal_forcing=false]}
  - {name: simpl-clip-sets-x3, method: simpl, args: [--epochs, "100", --critic-clips-skills,
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, updates_per_epoch=300]}
  - {name: dcmrl-sets-x3, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, updates_per_epoch=300, --set, goal_forcing=false]}
  - {name: simpl-clip-sets-x3-200ep, method: simpl, args: [--epochs, "200", --critic-clips-skills,
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, updates_per_epoch=300]}
  - {name: dcmrl-sets-x3-200ep, method: dcmrl, args: [--epochs, "200",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, updates_per_epoch=300, --set, goal_forcing=false]}
  - {name: simpl-clip-sets-b1024, method: simpl, args: [--epochs, "100", --critic-clips-skills,
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, batch_per_task=1024]}
  - {name: dcmrl-sets-goal, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, goal_forcing=true]}
  - {name: dcmrl-sets-b1024, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, batch_per_task=1024, --set, goal_forcing=false]}
  # the control for DCMRL's goal forcing (the first setting whose context steered): the same forcing for
  # SiMPL + clip (SiMPL's code has none; config.json then records method "dcmrl", the suite name says what it is)
  - {name: simpl-clip-sets-goal, method: simpl, args: [--epochs, "100", --critic-clips-skills,
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, goal_forcing=true]}
  # goal forcing with 3x the updates (300 an epoch): whether more gradient work helps once the context
  # steers; about 2 CPU-h, inside the issue's 3 CPU-h cap for a CPU preset
  - {name: dcmrl-sets-goal-x3, method: dcmrl, args: [--epochs, "100",
      --set, posterior_transitions=1024, --set, encoder_buffer=4000, --set, warmup_encoder_transitions=1024,
      --set, goal_forcing=true, --set, updates_per_epoch=300]}

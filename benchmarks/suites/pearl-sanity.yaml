name: pearl-sanity
description: >-
  Proof that our PEARL is PEARL, on a task family where PEARL is known to work - an open 7x7 maze,
  dense reward exp(-distance), goals 1-3 cells from the start (the train10 and target goals carried
  onto the open layout, disjoint), success within 1.0 (the paper's radius), 200-step episodes. PEARL meta-trains on the
  10 training goals (primitive actions, no skills), then on each of the 10 held-out goals it runs 20
  conditioning episodes in prior mode and acts with the inferred context, no gradient step. Beside it
  SAC without meta-training (PEARL's own SAC learner from random weights, one update per env step)
  with the same 40 episodes. The critic bootstraps through success terminations (oyster's goal tasks
  never terminate; with a dense reward a terminal goal would be avoided).
domain: maze
preset: quick
dataset: {preset: smoke, seed: 0}  # unused: neither method needs skills
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
seeds: [0]
episodes: 40
condition_episodes: 20
env_kwargs:
  layout: |-
    #########
    #OOOOOOO#
    #OOOOOOO#
    #OOOOOOO#
    #OOOOOOO#
    #OOOOOOO#
    #OOOOOOO#
    #OOOOOOO#
    #########
  reward_type: dense
  allow_degenerate: true  # the carried goals collide on this small layout (listed in a warning)
  success_radius: 1.0
  max_episode_steps: 200
methods:
  - name: pearl
    method: pearl
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64]
  - name: sac-scratch
    method: pearl-sac
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64]

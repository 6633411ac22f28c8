name: pearl-sanity-v1
description: >-
  The first design of pearl-sanity (kept to reproduce docs/results/pearl-sanity-v1/; PEARL failed it), on a task family where PEARL is known to work: an open 7x7 maze,
  start in the centre (4, 4), dense reward exp(-distance), 200-step episodes, success within 0.5.
  PEARL meta-trains on 8 goals on a ring of radius 3 around the start (every 45 degrees), then on
  each of the 8 held-out goals halfway between them (radius 3, rotated 22.5 degrees) runs 20
  conditioning episodes in prior mode and acts with the inferred context, no gradient step. Beside
  it SAC without meta-training (PEARL's own SAC learner from random weights, one update per env
  step) with the same 40 episodes. The reward scale and the KL weight set how much the context may
  carry: with exp(-d) rewards in [0, 1] oyster's scale 5 collapses the posterior to the prior
  (measured, docs/fidelity.md), so three balances are run - scale 100 with oyster's KL weight 0.1,
  scale 100 with weight 1.0, scale 20 with weight 0.1 - and the last for 150 epochs of 1000
  updates (150,000 updates, oyster's ratio of updates to env steps). The critic bootstraps
  through success terminations (oyster's goal tasks never terminate; with a dense reward a terminal
  goal would be avoided).
domain: maze
preset: quick
dataset: {preset: smoke, seed: 0}  # unused: neither method needs skills
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7]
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
  start: [4.0, 4.0]
  reward_type: dense
  success_radius: 0.5
  max_episode_steps: 200
meta_env_kwargs:
  goals: [[1.0, 4.0], [1.88, 6.12], [4.0, 7.0], [6.12, 6.12], [7.0, 4.0], [6.12, 1.88], [4.0, 1.0], [1.88, 1.88]]
target_env_kwargs:
  goals: [[1.23, 5.15], [2.85, 6.77], [5.15, 6.77], [6.77, 5.15], [6.77, 2.85], [5.15, 1.23], [2.85, 1.23], [1.23, 2.85]]
methods:
  - name: pearl
    method: pearl
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64, --set, reward_scale=100]
  - name: pearl-kl1
    method: pearl
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64, --set, reward_scale=100, --set, kl_weight=1.0]
  - name: pearl-s20
    method: pearl
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64, --set, reward_scale=20]
  - name: pearl-s20-long
    method: pearl
    args: [--epochs, "150", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64, --set, reward_scale=20, --set, updates_per_epoch=1000]
  - name: sac-scratch
    method: pearl-sac
    args: [--epochs, "200", --set, max_episode_steps=0, --set, bootstrap_terminal=true, --set, batch_size=64, --set, reward_scale=100]

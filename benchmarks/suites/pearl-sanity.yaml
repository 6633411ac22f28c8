name: pearl-sanity
description: >-
  Proof that our PEARL is PEARL, on a task family built like oyster's point robot, where PEARL is
  known to work: an open 7x7 maze, start in the centre (4, 4), reward -distance (the point robot's),
  80-step episodes (a goal-seeing SAC needs about 55), success within 0.5. PEARL meta-trains on 8
  goals on a ring of radius 3 around the start (every 45 degrees), then on each of the 8 held-out
  goals halfway between them (rotated 22.5 degrees) runs 20 conditioning episodes in prior mode and
  acts with the inferred context, no gradient step. Beside it SAC without meta-training (PEARL's own
  SAC learner from random weights, one update per env step) with the same 40 episodes. Collection
  as oyster's: per epoch 5 tasks, each 400 steps in prior mode (5 episodes, a fresh context each:
  oyster's num_steps_prior) and 400 in posterior mode, 500 updates (oyster's ratio of updates to
  steps is 2000 to 4000); reward scale 5 (oyster's default). The first design (exp(-d) rewards,
  one 200-step episode per mode) failed: pearl-sanity-v1.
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
  reward_type: distance
  success_radius: 0.5
  max_episode_steps: 80
meta_env_kwargs:
  goals: [[1.0, 4.0], [1.88, 6.12], [4.0, 7.0], [6.12, 6.12], [7.0, 4.0], [6.12, 1.88], [4.0, 1.0], [1.88, 1.88]]
target_env_kwargs:
  goals: [[1.23, 5.15], [2.85, 6.77], [5.15, 6.77], [6.77, 5.15], [6.77, 2.85], [5.15, 1.23], [2.85, 1.23], [1.23, 2.85]]
methods:
  - name: pearl
    method: pearl
    args: [--epochs, "100", --set, max_episode_steps=0, --set, batch_size=64, --set, reward_scale=5, --set, prior_episodes=5, --set, posterior_episodes=5, --set, initial_episodes=5, --set, updates_per_epoch=500]
  - name: sac-scratch
    method: pearl-sac
    args: [--epochs, "100", --set, max_episode_steps=0, --set, batch_size=64, --set, reward_scale=5, --set, prior_episodes=5, --set, posterior_episodes=5, --set, initial_episodes=5, --set, updates_per_epoch=500]

name: pearl-sanity
description: >-
  Proof that our PEARL is PEARL, on a task family built like oyster's point robot, where PEARL is
  known to work: an open 7x7 maze, start in the centre (4, 4), reward -distance (the point robot's),
  80-step episodes (a goal-seeing SAC needs about 55), success within 0.5. PEARL meta-trains on 24
  goals on a ring of radius 3 around the start (every 15 degrees, dense as the point robot's goal
  arc), then on each of 8 held-out goals of the same ring (7.5 degrees off the training goals, 0.39
  from the nearest) runs 20 conditioning episodes in prior mode and acts with the inferred context,
  no gradient step (three trial seeds per goal on the one meta-training). Beside it SAC without meta-training (PEARL's own SAC learner from random
  weights, one update per env step) with the same 40 episodes. Collection as oyster's: per epoch 5
  tasks, each 400 steps in prior mode (5 episodes, a fresh context each: oyster's num_steps_prior)
  and 400 in posterior mode, 500 updates (oyster: 2000 per 4000 steps); reward scale 5 (oyster's
  default); 200 epochs. Earlier designs failed: pearl-sanity-v1 (exp(-d) rewards, one 200-step
  episode per mode, 8 training goals) and, in the README, the same family as this with 8 goals.
domain: maze
preset: quick
dataset: {preset: smoke, seed: 0}  # unused: neither method needs skills
meta_train_env: DCMRLMaze-train10-v0
target_env: DCMRLMaze-target-v0
tasks: [0, 1, 2, 3, 4, 5, 6, 7]
seeds: [0, 1, 2]
meta_seed: 0  # one meta-training; three trial seeds per held-out goal (conditioning differs)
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
  goals: [[7.0, 4.0], [6.9, 4.78], [6.6, 5.5], [6.12, 6.12], [5.5, 6.6], [4.78, 6.9], [4.0, 7.0], [3.22, 6.9], [2.5, 6.6], [1.88, 6.12], [1.4, 5.5], [1.1, 4.78], [1.0, 4.0], [1.1, 3.22], [1.4, 2.5], [1.88, 1.88], [2.5, 1.4], [3.22, 1.1], [4.0, 1.0], [4.78, 1.1], [5.5, 1.4], [6.12, 1.88], [6.6, 2.5], [6.9, 3.22]]
target_env_kwargs:
  goals: [[6.97, 4.39], [5.83, 6.38], [3.61, 6.97], [1.62, 5.83], [1.03, 3.61], [2.17, 1.62], [4.39, 1.03], [6.38, 2.17]]
methods:
  - name: pearl
    method: pearl
    args: [--epochs, "200", --set, max_episode_steps=0, --set, batch_size=64, --set, reward_scale=5, --set, prior_episodes=5, --set, posterior_episodes=5, --set, initial_episodes=5, --set, updates_per_epoch=500]
  - name: sac-scratch
    method: pearl-sac
    args: [--epochs, "200", --set, max_episode_steps=0, --set, batch_size=64, --set, reward_scale=5, --set, prior_episodes=5, --set, posterior_episodes=5, --set, initial_episodes=5, --set, updates_per_epoch=500]

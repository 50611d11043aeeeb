# @package _global_
# The paper's scenario: paper layout, paper network, double DQN, target copy every 10,000
# action steps, 250-step replications, 80,000 replications per scenario.
experiment: paper
train:
  replications: 80000
loss:
  target_update_frames: 10000
env:
  max_steps: 250

name: cube
action_dim: 5
frameskip: 5
history: 3
eval_offset: 25
eval_budget: 50

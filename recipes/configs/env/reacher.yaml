name: reacher
action_dim: 2
frameskip: 5
history: 3
eval_offset: 25
eval_budget: 50

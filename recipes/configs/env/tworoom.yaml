name: tworoom
action_dim: 2       # raw action; blocks are frameskip x action_dim
frameskip: 5
history: 3
eval_offset: 25     # goal = +25 env steps (LeWM protocol)
eval_budget: 50     # env steps per pair

# gymnasium-robotics PointMaze_UMaze-v3 from pixels (aniso_envs/PointMaze-UMaze-v0; docs/environments.md).
# 0.01 s per env step: 25 steps move the waypoint-policy ball ~0.9 m on average (13 % of such
# pairs start within the 0.45 m success radius).
name: pointmaze
action_dim: 2
frameskip: 5
history: 3
eval_offset: 25
eval_budget: 50

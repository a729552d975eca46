# gymnasium-robotics PointMaze_Medium-v3 from pixels (aniso_envs/PointMaze-Medium-v0; docs/environments.md).
# 25 env steps move the waypoint-policy ball ~0.9 m on average (7 % of such pairs start within 0.45 m).
name: pointmaze_medium
action_dim: 2
frameskip: 5
history: 3
eval_offset: 25
eval_budget: 50

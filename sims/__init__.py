"""The executed simulation (the `sim` extra: Newton with MuJoCo, OMPL): the labels' candidates run in physics.

- `gate` (the IK gate along both template halves), `planner` (OMPL RRT-Connect checked by our Warp
  collision kernels), `world` (the Newton / MuJoCo world: the Panda and a cuboid held by friction),
  `executor` (one candidate: gate, plan, physics, outcome);
- `exec_sim` (`wgp exec-sim`: the executed set and label agreement), `compare` (`wgp compare`: Table 1);
  their run folders are `wgp.runs.RunDir`s.

What a user looks at (the viewer, the report) is in `present`, one layer up.
"""

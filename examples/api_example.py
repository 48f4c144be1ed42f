"""The Python API (``import toolbox``): run a scenario, read its summary and log; solve one MPC state.

Run from the repository root: ``python examples/api_example.py``.
"""

import numpy as np

import toolbox

scenario = toolbox.load_scenario("scenarios/medium_push.yaml")
result = toolbox.run_scenario(scenario, backend="reduced")  # the file says pybullet; reduced is faster
s = result.summary
print("recovered:", s["recovered"], "| states:", " -> ".join(x["state"] for x in s["states"]))
print(f"psi_max = {s['psi_max']:.3f} rad, psi_dot at impact = {s['psi_dot_impact']:.2f} rad/s")
print("log:", len(result.log["t"]), "control steps;", sorted(result.log)[:6], "...")

robot = toolbox.Robot(toolbox.load_robot("configs/robots/pepper.yaml"))
ctrl = toolbox.load_controller("configs/controllers/paper.yaml")
mpc = toolbox.build_mpc(robot, ctrl, "tilt", "front")
state = toolbox.MpcState(b=np.zeros((2, 3)), c=np.zeros((2, 3)), psi=[0.05, 0.5, 0.0])
plan = mpc.solve(state)
print(f"tilt MPC: {plan.status}, fallback {plan.fallback}, psi over the horizon peaks at "
      f"{plan.trajectories['psi'].max():.3f} rad, first base jerk {plan.trajectories['jerk_b'][0]:.1f} m/s^3")

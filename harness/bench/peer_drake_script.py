"""Drake DirectCollocation + IPOPT peer, run as a plain script in the peer environment.

``python peer_drake_script.py < spec.json > answer.json``; it imports nothing from
lienewton (only its sibling ``peer_drake_common.py``, from its own directory) and downloads
nothing.  The spec and answer are the Crocoddyl script's
(``peer_crocoddyl_script.py``), but for these keys:

* the model is a continuous-time ``MultibodyPlant`` (time step 0) parsed from the MJCF or
  URDF; a named joint without an actuator (a URDF has none) gets a JointActuator, so u
  are joint torques τ = B u with B the plant's actuation matrix (refused unless it is a
  permutation: the cost weighs joint torques).  The spec's optional ``armature`` (n,)
  becomes each named joint's actuator rotor inertia with gear ratio 1 (Drake's reflected
  inertia ρ²I_r, added to the mass matrix's diagonal).  A URDF's root link is welded to
  the world (Drake would make it a free body).  A continuous plant does not enforce
  joint limits, so neither side has joint-range bounds.
* check: τ such that the plant's own forward dynamics (``CalcTimeDerivatives`` with the
  actuation input fixed to u, the system DirectCollocation transcribes) gives a at
  (q, v), from n + 1 evaluations (a is affine in u).
* solve: ``N`` intervals of equal, fixed length t_f/N (Hermite–Simpson collocation, N + 1
  knots), the start and goal states as equality constraints, running cost
  ``AddRunningCost(uᵀWu)`` (Drake's trapezoid over the knots), IPOPT with ``tol``
  and ``max_iter``; the initial trajectory is the spec's, linearly interpolated onto the
  knots (a first-order hold in u, cubic Hermite in x).  Answer ``tau`` (N + 1, n) at the
  knots, ``hold`` = "foh" (Drake's input trajectory is linear between knots), and
  ``iterations`` from IPOPT's output file (``file_print_level`` 3; ``print_level`` 0
  keeps the console quiet).  ``solve_s`` times ``Solve`` alone.

Every answer carries ``versions`` (drake, numpy).
"""


import numpy as np
from peer_drake_common import collocation, initial_guess, interp, run, solve_ipopt, status


def plant_for(spec):
    """The finalised continuous plant, its context, and the named joints' indices into q
    (= v, one-dof joints) and into u."""
    import logging

    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    logging.getLogger("drake").setLevel(logging.ERROR)  # MJCF options Drake ignores
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(spec["model"])
    if spec["model"].lower().endswith(".urdf"):  # a URDF's root link is fixed, as in
        import xml.etree.ElementTree as ET  # MuJoCo and Pinocchio: weld it to the world

        root = ET.parse(spec["model"]).getroot()
        children = {c.get("link") for c in root.iter("child")}
        base = [e.get("name") for e in root.findall("link") if e.get("name") not in children]
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base[0]))
    actuated = {plant.get_joint_actuator(i).joint().name()
                for i in plant.GetJointActuatorIndices()}
    armature = spec.get("armature") or [0.0] * len(spec["joints"])
    for name, rotor in zip(spec["joints"], armature, strict=True):
        if not plant.HasJointNamed(name):
            raise SystemExit(f"drake peer: joint {name!r} not in the model")
        if name not in actuated:
            plant.AddJointActuator(f"{name}_torque", plant.GetJointByName(name))
        if rotor:
            for i in plant.GetJointActuatorIndices():
                act = plant.get_joint_actuator(i)
                if act.joint().name() == name:
                    act.set_default_rotor_inertia(float(rotor))
                    act.set_default_gear_ratio(1.0)
    plant.Finalize()
    joints = [plant.GetJointByName(name) for name in spec["joints"]]
    if any(j.num_positions() != 1 or j.num_velocities() != 1 for j in joints):
        raise SystemExit("drake peer: every named joint must have one position")
    perm = np.array([j.position_start() for j in joints])
    n = plant.num_velocities()
    if plant.num_positions() != n or sorted(perm) != list(range(n)):
        raise SystemExit(f"drake peer: joints {spec['joints']} do not cover the plant's {n}")
    B = plant.MakeActuationMatrix()
    if B.shape != (n, n) or not np.allclose(np.abs(B) @ np.ones(n), 1) or \
            not np.allclose(B.T @ B, np.eye(n)):
        raise SystemExit(f"drake peer: actuation matrix is not a permutation: {B.tolist()}")
    return plant, plant.CreateDefaultContext(), perm, B


def check(spec):
    plant, ctx, perm, B = plant_for(spec)
    n = plant.num_velocities()
    port = plant.get_actuation_input_port()
    deriv = plant.AllocateTimeDerivatives()
    out = []
    for s in spec["states"]:
        q, v, a = (np.asarray(s[k], float) for k in ("q", "v", "a"))
        qq, vv = np.zeros(n), np.zeros(n)
        qq[perm], vv[perm] = q, v
        plant.SetPositions(ctx, qq)
        plant.SetVelocities(ctx, vv)

        def fd(tau):
            port.FixValue(ctx, B.T @ tau)  # u with B u = τ
            plant.CalcTimeDerivatives(ctx, deriv)
            return deriv.get_vector().CopyToVector()[n:]

        a0 = fd(np.zeros(n))
        Minv = np.column_stack([fd(e) - a0 for e in np.eye(n)])
        acc = np.zeros(n)
        acc[perm] = a
        out.append(np.linalg.solve(Minv, acc - a0)[perm].tolist())
    return {"tau": out, "gravity": plant.gravity_field().gravity_vector().tolist()}


def solve(spec):
    plant, ctx, perm, B = plant_for(spec)
    n = plant.num_velocities()
    N = int(spec["N"])
    w = np.asarray(spec["weights"], float)
    dc, prog, to_plant = collocation(plant, ctx, spec, perm)
    tau = B @ dc.input()  # joint torques, plant order
    Wp = np.zeros(n)
    Wp[perm] = w
    dc.AddRunningCost(sum(Wp[j] * tau[j] * tau[j] for j in range(n)))
    init = spec["initial"]

    def inputs(t):
        U = np.zeros((n, N + 1))
        U[perm] = interp(init["t"], init["tau"], t).T
        return B.T @ U

    initial_guess(dc, spec, to_plant, inputs)
    result, solve_s, iterations = solve_ipopt(prog, spec)
    Xs = np.column_stack([result.GetSolution(dc.state(k)) for k in range(N + 1)])
    Us = np.column_stack([result.GetSolution(dc.input(k)) for k in range(N + 1)])
    taus = (B @ Us)[perm].T
    times = dc.GetSampleTimes(result)
    return {
        "t": np.asarray(times).tolist(), "hold": "foh", "tau": taus.tolist(),
        "q": Xs[perm].T.tolist(), "v": Xs[n + perm].T.tolist(),
        "iterations": iterations, "status": status(result),
        "cost": float(result.get_optimal_cost()), "solve_s": solve_s,
    }


if __name__ == "__main__":
    run(check, solve)

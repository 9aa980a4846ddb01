"""Drake DirectCollocation + IPOPT on an under-actuated swing-up, run as a plain script in
the peer environment (issue 24's bench; ``harness/bench/swingup_rows.py``).

``python peer_drake_swingup_script.py < spec.json > answer.json``; it imports nothing from
lienewton (only its sibling ``peer_drake_common.py``, from its own directory) and downloads
nothing.  Drake parses the MJCF itself into a continuous-time
``MultibodyPlant`` (time step 0; joint damping as the file gives it); its actuation input
is the plant's own (one entry per ``<motor>``), with its effort limit lifted: Drake's MJCF
parser turns ``ctrlrange`` into an effort limit that the plant clamps u to, and does not
apply ``gear`` (measured on the dm-control cart-pole: u clamped to ±1 N, where MuJoCo
applies gear × ctrl ≤ 10 N), so the bounds are the spec's constraints instead.  Spec keys:

* ``mode``: "check" or "solve"; ``model``: the MJCF path; ``joints``: the joint names in
  the order of q (one DOF each, every joint of the plant).
* check: ``states`` [{q, v, a}]: the generalized forces τ (the full vector, passive joints
  included) that the plant's forward dynamics (``CalcTimeDerivatives``, the system
  DirectCollocation transcribes) needs to give a at (q, v), through the applied generalized
  force input (a is affine in it: n + 1 evaluations); and ``actuation`` (n, nu): the
  plant's generalized force per unit actuation input, measured the same way, so that the
  caller can map its actuator forces f to Drake's input u (Drake's MJCF parser does not
  apply ``gear``: u is the joint torque).
* solve: ``t_f``, ``N`` intervals of equal, fixed length t_f/N (Hermite–Simpson, N + 1
  knots), ``x0``/``xf`` (q then v) as equality constraints, ``weights`` (nu,) on u in the
  running cost ``AddRunningCost(Σ w u²)`` (Drake's trapezoid over the knots), ``u_lower``
  ``u_upper`` (nu,) bounds on u at every knot (null: none), IPOPT ``tol`` and
  ``max_iter``; the initial trajectory ``initial`` {t, q, v, u} is interpolated onto the
  knots (first-order hold in u and x).  Answer: ``t`` the knots, ``u`` (N + 1, nu) there
  (``hold`` = "foh": Drake's input is linear between knots), ``sample_t`` /
  ``sample_q`` / ``sample_v``: the state trajectory (Drake's cubic Hermite reconstruction)
  at the spec's ``sample_times``, ``iterations`` from IPOPT's output file, ``status``,
  ``cost`` (Drake's), ``solve_s`` (``Solve`` alone).

Every answer carries ``versions`` (drake, numpy).
"""


import numpy as np
from peer_drake_common import collocation, initial_guess, interp, run, solve_ipopt, status


def plant_for(spec):
    """The finalised continuous plant, its context, and each named joint's index in q."""
    import logging

    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    logging.getLogger("drake").setLevel(logging.ERROR)  # MJCF options Drake ignores
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(spec["model"])
    # Drake's MJCF parser makes ctrlrange the actuator's effort limit, which the plant clamps
    # its input to (the dm-control cart-pole's ±1 N where MuJoCo gives gear × ctrl = ±10 N):
    # lifted, so that u is the joint force itself and the spec's bounds are the limits
    for i in plant.GetJointActuatorIndices():
        plant.get_joint_actuator(i).set_effort_limit(np.inf)
    plant.Finalize()
    joints = [plant.GetJointByName(name) for name in spec["joints"]]
    if any(j.num_positions() != 1 or j.num_velocities() != 1 for j in joints):
        raise SystemExit("drake swing-up peer: every named joint must have one position")
    perm = np.array([j.position_start() for j in joints])
    n = plant.num_velocities()
    if plant.num_positions() != n or sorted(perm) != list(range(n)):
        raise SystemExit(f"drake swing-up peer: joints {spec['joints']} do not cover the "
                         f"plant's {n}")
    return plant, plant.CreateDefaultContext(), perm


def check(spec):
    plant, ctx, perm = plant_for(spec)
    n, nu = plant.num_velocities(), plant.num_actuators()
    act = plant.get_actuation_input_port()
    gen = plant.get_applied_generalized_force_input_port()
    deriv = plant.AllocateTimeDerivatives()

    def accel(u, tau):
        act.FixValue(ctx, u)
        gen.FixValue(ctx, tau)
        plant.CalcTimeDerivatives(ctx, deriv)
        return deriv.get_vector().CopyToVector()[n:]

    out, actuation = [], None
    for s in spec["states"]:
        q, v, a = (np.asarray(s[k], float) for k in ("q", "v", "a"))
        qq, vv, aa = np.zeros(n), np.zeros(n), np.zeros(n)
        qq[perm], vv[perm], aa[perm] = q, v, a
        plant.SetPositions(ctx, qq)
        plant.SetVelocities(ctx, vv)
        a0 = accel(np.zeros(nu), np.zeros(n))
        Minv = np.column_stack([accel(np.zeros(nu), e) - a0 for e in np.eye(n)])
        out.append(np.linalg.solve(Minv, aa - a0)[perm].tolist())
        if actuation is None:  # τ per unit input: M (a(u = e_k) − a0)
            cols = [np.linalg.solve(Minv, accel(e, np.zeros(n)) - a0) for e in np.eye(nu)]
            actuation = np.column_stack(cols)[perm].tolist()
    return {"tau": out, "actuation": actuation}


def solve(spec):
    plant, ctx, perm = plant_for(spec)
    n, nu = plant.num_velocities(), plant.num_actuators()
    N = int(spec["N"])
    w = np.asarray(spec["weights"], float)
    dc, prog, to_plant = collocation(plant, ctx, spec, perm)
    u = dc.input()
    dc.AddRunningCost(sum(w[k] * u[k] * u[k] for k in range(nu)))
    lo, hi = spec.get("u_lower"), spec.get("u_upper")
    if lo is not None and hi is not None:
        for k in range(N + 1):
            prog.AddBoundingBoxConstraint(np.asarray(lo, float), np.asarray(hi, float),
                                          dc.input(k))
    init = spec["initial"]
    t = initial_guess(dc, spec, to_plant, lambda t: interp(init["t"], init["u"], t).T)
    result, solve_s, iterations = solve_ipopt(prog, spec)
    Us = np.column_stack([result.GetSolution(dc.input(k)) for k in range(N + 1)])
    xtraj = dc.ReconstructStateTrajectory(result)
    ts = np.asarray(spec.get("sample_times", t.tolist()), float)
    S = np.column_stack([xtraj.value(float(tk)).ravel() for tk in ts])
    return {
        "t": np.asarray(dc.GetSampleTimes(result)).tolist(), "hold": "foh",
        "u": Us.T.tolist(), "sample_t": ts.tolist(), "sample_q": S[perm].T.tolist(),
        "sample_v": S[n + perm].T.tolist(), "iterations": iterations,
        "status": status(result), "cost": float(result.get_optimal_cost()),
        "solve_s": solve_s,
    }


if __name__ == "__main__":
    run(check, solve)

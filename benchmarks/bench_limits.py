"""The limits of batching PyBullet clients on a CPU, measured in one run.

    python benchmarks/bench_limits.py [--steps 20000]

* the cost of each of the three calls a controller of the biped makes per physics step
  (``getJointStates``, ``setJointMotorControlArray``, ``stepSimulation``), in us;
* ``stepSimulation`` of one world holding 1, 2 and 8 bipeds (no collisions between
  them: the ground is the model's spring-damper, not a body), in us per call;
* one client stepped alone against two clients stepped in two threads (the same number
  of steps each): equal wall times would mean PyBullet releases the GIL.

The last stdout line is one JSON object (``docs/speed.md`` cites it).
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import pybullet

from cpgrl.envs.physics.bullet import BipedClient, _quiet_stdout, urdf_path


def per_call_us(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def world_step_us(n_bodies: int, n: int) -> float:
    """One PyBullet world with ``n_bodies`` bipeds (motors off, legs bent), per step."""
    with _quiet_stdout():
        cid = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.setGravity(0, 0, -9.8, physicsClientId=cid)
        pybullet.setPhysicsEngineParameter(
            fixedTimeStep=1e-3, numSubSteps=0, numSolverIterations=50, physicsClientId=cid
        )
        for _ in range(n_bodies):
            body = pybullet.loadURDF(
                urdf_path(), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )  # fmt: skip
            pybullet.setJointMotorControlArray(
                body, list(range(6)), pybullet.VELOCITY_CONTROL, forces=[0.0] * 6,
                physicsClientId=cid,
            )  # fmt: skip
            for j, q in enumerate((0.0, 1.09, -0.15, 0.3, 0.2, 0.3)):
                pybullet.resetJointState(body, j, q, 0.0, physicsClientId=cid)
        return per_call_us(lambda: pybullet.stepSimulation(physicsClientId=cid), n)
    finally:
        pybullet.disconnect(physicsClientId=cid)


def threads_wall_s(n: int) -> tuple[float, float]:
    """Wall seconds of ``n`` steps of one client, and of ``n`` steps of each of two
    clients in two threads."""
    a, b = BipedClient(), BipedClient()

    def run(phys):
        step = phys._step
        for _ in range(n):
            step()

    t0 = time.perf_counter()
    run(a)
    one = time.perf_counter() - t0
    threads = [threading.Thread(target=run, args=(p,)) for p in (a, b)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return one, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    n = ap.parse_args().steps
    phys = BipedClient()
    body, joints = phys.body, phys.joints
    zeros = [0.0] * 6
    out = {
        "getJointStates_us": per_call_us(lambda: phys._get_states(body, joints), n),
        "setJointMotorControlArray_us": per_call_us(
            lambda: phys._set_motors(body, joints, pybullet.TORQUE_CONTROL, forces=zeros), n
        ),
        "stepSimulation_us": per_call_us(phys._step, n),
    }
    for k in (1, 2, 8):
        out[f"world_of_{k}_stepSimulation_us"] = world_step_us(k, max(n // k, 1000))
    one, two = threads_wall_s(2 * n)
    out["one_client_wall_s"] = one
    out["two_clients_two_threads_wall_s"] = two
    out["thread_speedup"] = 2 * one / two
    print(json.dumps({k: round(v, 3) for k, v in out.items()}))


if __name__ == "__main__":
    main()

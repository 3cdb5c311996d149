"""Why the real-time loop overshoots through the bridge with an encoder: reproduced in the core.

In real time through the hardware bridge and a driver (test/fake_driver.py) at 1 kHz, the
command answering sample k reaches the driver sometimes before its next tick and mostly after
it: over a period the driver holds u_k, u_(k-1) or u_(k-2) (measured from a bag: 18 % / 51 % /
31 % in one 6 s run), and it reports honestly which voltage it held. This script runs the core's
sampled-data loop (the blocks the nodes run) with that actuation: the voltage held over each
period drawn from the three latest commands, the observer told the one really applied; with y
exact and with y quantized like a 4096-count encoder (core/sensor.py).

Usage: ``python bench/actuation_jitter.py [--seconds 8] [--seeds 5]``. Core only, a few seconds.
"""

from __future__ import annotations

import argparse

import numpy as np

from egeso_smc_ros.core import load_scenario
from egeso_smc_ros.core.sampled import SampledController, SampledObserver, SampledPlant, sample_time
from egeso_smc_ros.core.sensor import Sensor


def overshoot(counts: int, held: tuple[float, float, float], seconds: float, seed: int) -> float:
    """Overshoot [%] of theta on the SLFM step; ``held``: probabilities that the driver holds
    u_k, u_(k-1), u_(k-2) over a period."""
    sc = load_scenario("slfm")
    loop, dt = sc.build_loop("proposed"), sc.step
    rng = np.random.default_rng(seed)
    plant = SampledPlant(loop.plant, loop.initial_states()[0])
    observer = SampledObserver(loop.observer, loop.x_hat0, dt)
    controller = SampledController(loop.controller, dt)
    sensor = Sensor(counts_per_rev=counts)
    latest = [0.0, 0.0, 0.0]
    applied, theta = 0.0, []
    for k in range(round(seconds / dt) + 1):
        t = sample_time(k, dt)
        est = observer.update(sensor.measure(plant.output()), applied)
        out = controller.update(t, est, loop.setpoint(t))
        latest = [out.u, *latest[:2]]
        applied = latest[rng.choice(3, p=held)]
        theta.append(plant.x[0])
        plant.step(applied, loop.disturbance(t), dt)
    r = loop.setpoint(seconds)
    return 100.0 * (max(theta) - r) / r


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    cases = {
        "on time": (1.0, 0.0, 0.0),
        "always one late": (0.0, 1.0, 0.0),
        "as measured": (0.18, 0.51, 0.31),
    }
    print("overshoot of theta [%], median (min-max) over seeds")
    for counts in (0, 4096):
        for label, held in cases.items():
            values = [overshoot(counts, held, args.seconds, seed) for seed in range(args.seeds)]
            print(
                f"  theta {'exact' if not counts else f'{counts} counts':<11} actuation {label:<16}"
                f" {np.median(values):6.2f} ({min(values):.2f}-{max(values):.2f})"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

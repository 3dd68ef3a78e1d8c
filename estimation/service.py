"""One bus in service: passenger loads per stop, simulated trips and their true mass over time.

Telematics fleets with a *known* time-weighted mass distribution, for testing and measuring
:mod:`busuq.estimation.fleet` and the distribution fits. The bus carries ``n`` passengers
of ``passenger_kg`` each on top of its empty mass, at most its capacity
``(laden_kg - empty_kg) / passenger_kg``; at every stop each passenger alights with
probability ``q`` and ``Poisson(lam)`` board (then the load is clipped to the capacity), so
a trip's load relaxes towards ``lam / q`` passengers. Scenarios (:data:`SCENARIOS`):

- ``"unimodal"``: every trip its own demand level, ``lam / q ~ capacity x Beta(4.5, 4)``
  (one hump around 60 % full, a longer tail towards the empty bus);
- ``"rush_hour"``: 35 % of the trips in a rush hour (about 75 % full) and the others off-peak
  (about 20 % full): two humps;
- ``"terminal"``: the trips are runs of a line: the load builds up along the line, everyone
  alights at its last stop and the bus drives the leg to the terminal *empty* (a point mass at
  the empty mass of several per cent of the driving time), then boards the next run.

:func:`simulate_service` simulates the trips (:func:`~busuq.estimation.simulate.simulate_batch`
with the scheduled masses) and returns the logs with the truth: the mass at every logged
moving sample, whose distribution (each 1 Hz sample one second) is the time-weighted truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from busuq.estimation.bus import NOMINAL, BusSpec, BusVariation, TripConditions
from busuq.estimation.logs import Log
from busuq.estimation.simulate import simulate_batch
from busuq.utils.validation import MASS_RANGE_KG, check_count

#: Passenger-load scenarios of :func:`passenger_schedules`.
SCENARIOS = ("unimodal", "rush_hour", "terminal")
#: Stops scheduled per trip (more than a trip of a few hours reaches).
_STOPS = 400


@dataclass
class ServiceFleet:
    """Simulated telematics trips of one bus and their truth.

    Attributes:
        logs: the trips (1 Hz telematics logs; ``mass_timeline_kg`` holds the true mass).
        moving_masses_kg: per trip the true mass at every logged sample where the bus moves
            (true speed > 0): their union, one second each, is the driving-time truth.
        all_masses_kg: per trip the true mass at every logged sample (standing included).
        scenario: the scenario name.
    """

    logs: list[Log]
    moving_masses_kg: list[np.ndarray]
    all_masses_kg: list[np.ndarray]
    scenario: str

    def driving_time_truth(self) -> np.ndarray:
        """The true mass at every moving second of every trip (the time-weighted truth)."""
        return np.concatenate(self.moving_masses_kg)


def passenger_schedules(
    scenario: str,
    n_trips: int,
    rng: np.random.Generator | int,
    *,
    empty_kg: float = 12_200.0,
    laden_kg: float = 20_000.0,
    passenger_kg: float = 68.0,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Initial masses and per-stop masses of ``n_trips`` trips (see the module docstring).

    Returns:
        ``(initial_kg (n_trips,), [stop masses (400,) per trip])``.

    Raises:
        ValueError: unknown scenario, bad count or masses.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario={scenario!r} is not one of {SCENARIOS}")
    check_count("n_trips", n_trips, lo=1)
    lo, hi = MASS_RANGE_KG
    if not (lo <= empty_kg < laden_kg <= hi) or passenger_kg <= 0:
        raise ValueError(f"empty_kg={empty_kg}, laden_kg={laden_kg}, passenger_kg="
                         f"{passenger_kg}: need {lo:g} <= empty < laden <= {hi:g} kg and a "
                         "positive passenger mass")
    rng = np.random.default_rng(rng)
    cap = int((laden_kg - empty_kg) // passenger_kg)
    init = np.zeros(n_trips)
    out = []
    for i in range(n_trips):
        q = rng.uniform(0.08, 0.2)  # share alighting per stop
        if scenario == "unimodal":
            target = cap * rng.beta(4.5, 4.0)
        elif scenario == "rush_hour":
            rush = rng.random() < 0.35
            target = cap * float(np.clip(rng.normal(0.75, 0.12) if rush
                                         else rng.normal(0.2, 0.08), 0.02, 1.1))
        else:
            target = cap * rng.beta(3.0, 3.0)
        lam = q * target
        if scenario == "terminal":
            n = int(rng.poisson(0.5 * target))  # boarded at the terminal
            line = int(rng.integers(10, 18))  # stops per run, the last one the end of line
            pos = int(rng.integers(0, line))
        else:
            n = int(min(cap, rng.poisson(target)))
        init[i] = empty_kg + passenger_kg * n
        stops = np.empty(_STOPS)
        for k in range(_STOPS):
            if scenario == "terminal":
                pos += 1
                if pos == line:  # end of the line: everyone alights, empty to the terminal
                    n = 0
                elif pos > line:  # the terminal: the next run boards
                    pos = 0
                    n = int(rng.poisson(0.5 * target))
                else:
                    frac = pos / line
                    n = n - int(rng.binomial(n, min(0.9, q * (1.0 + 3.0 * frac))))
                    n = n + int(rng.poisson(lam * 2.0 * (1.0 - frac)))
            else:
                n = n - int(rng.binomial(n, q)) + int(rng.poisson(lam))
            n = min(max(n, 0), cap)
            stops[k] = empty_kg + passenger_kg * n
        out.append(stops)
    return init, out


def simulate_service(
    scenario: str,
    n_trips: int,
    seed: int,
    *,
    variation: BusVariation | None = None,
    duration_s: float = 2700.0,
    vary_conditions: bool = True,
    empty_kg: float = 12_200.0,
    laden_kg: float = 20_000.0,
    batch: int = 200,
    spec: BusSpec = NOMINAL,
) -> ServiceFleet:
    """Simulate ``n_trips`` 1 Hz telematics trips of one bus in ``scenario`` (deterministic).

    Args:
        scenario: one of :data:`SCENARIOS`.
        n_trips: number of trips (logs).
        seed: seed of the schedules, the conditions and the simulation.
        variation: the bus (default: the nominal spec).
        duration_s: length of each trip in s.
        vary_conditions: draw per-trip conditions (wind, rolling resistance, bias drift).
        empty_kg, laden_kg: the bus's physical mass range.
        batch: trips integrated together.
        spec: nominal constants.
    """
    rng = np.random.default_rng(seed)
    init, stops = passenger_schedules(scenario, n_trips, rng, empty_kg=empty_kg,
                                      laden_kg=laden_kg)
    bus = variation or BusVariation()
    cond = [TripConditions.sample(rng) if vary_conditions else TripConditions()
            for _ in range(n_trips)]
    logs, moving, allm = [], [], []
    for s in range(0, n_trips, batch):
        sl = slice(s, s + batch)
        res = simulate_batch(init[sl], rng, duration_s=duration_s, rate_hz=1.0,
                             mode="telematics", variations=[bus] * len(init[sl]),
                             conditions=cond[sl], stop_masses_kg=stops[sl], spec=spec)
        for i, (lg, tr) in enumerate(zip(res.logs, res.truth, strict=True)):
            lg.source = f"service-{scenario}-seed{seed}-{s + i:04d}"
            logs.append(lg)
            moving.append(tr["mass_kg"][tr["speed_mps"] > 0.0])
            allm.append(tr["mass_kg"].copy())
    return ServiceFleet(logs, moving, allm, scenario)

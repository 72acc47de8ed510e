"""What checking the wire costs: the shipped decode of a job request against bare msgpack.

Measured side by side in one run, per message, best of several repeats:
- checked: `messages.decode(JobRequest)` and `messages.result_from_dict` for each result
  it carries: what the coordinator does with every request (types, bounds, tags);
- bare: `msgpack.unpackb` of the same bytes, no check at all (the floor);
and the same for a lone Result and a LeaseRenewal. The ratio says what the declarations
cost beyond reading the bytes; the microseconds say what that is next to a fold
(0.12-0.25 ms of coordinator CPU, `bench_farm.py`).

Run: python benchmarks/bench_wire.py [--repeat 7] [--number 2000]
"""

from __future__ import annotations

import argparse
import statistics
import timeit
from collections.abc import Callable

import msgpack

from cornerfarm.common import messages as m

JOB = m.Job("j0000123", 1, "paper", "1", "F2", "team-a", 7, 37, ["goal"], "synthetic", 120.0)
RESULT = m.result_of(
    JOB,
    ok=True,
    n=37,
    k=5,
    outcomes={"goal": 5, "saved": 12, "out": 20},
    worker="lab-pc01-4242",
    provenance={"seed": 7, "backend": "synthetic", "wall_s": 31.2, "cpu_s": 28.9},
)


def _checked_request(data: bytes) -> list[m.Result]:
    request = m.decode(data, m.JobRequest)
    return [m.result_from_dict(entry) for entry in request.results]


def cases() -> list[tuple[str, bytes, Callable[[bytes], object]]]:
    carrying = m.encode(
        m.JobRequest("lab-pc01-4242", 9, ["synthetic", "rcss"], [m.to_dict(RESULT)] * 8)
    )
    renewal = m.encode(m.LeaseRenewal("lab-pc01-4242", [(f"j{i:07d}", 1) for i in range(8)]))
    return [
        ("job request carrying 8 results", carrying, _checked_request),
        ("one result", m.encode(RESULT), lambda d: m.decode(d, m.Result)),
        ("renewal of 8 jobs", renewal, lambda d: m.decode(d, m.LeaseRenewal)),
    ]


def best_us(call: Callable[[], object], repeat: int, number: int) -> tuple[float, float]:
    """Best and median microseconds per call over `repeat` timings of `number` calls."""
    times = [t / number * 1e6 for t in timeit.repeat(call, number=number, repeat=repeat)]
    return min(times), statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--number", type=int, default=2000)
    args = parser.parse_args()
    print(f"{'message':34} {'bytes':>6} {'checked us':>11} {'bare us':>9} {'ratio':>6}")
    for name, data, checked in cases():
        c_best, c_median = best_us(lambda: checked(data), args.repeat, args.number)  # noqa: B023
        b_best, _ = best_us(lambda: msgpack.unpackb(data), args.repeat, args.number)  # noqa: B023
        print(
            f"{name:34} {len(data):>6} {c_best:>11.2f} {b_best:>9.2f} {c_best / b_best:>6.2f}"
            f"   (checked median {c_median:.2f} us)"
        )
    print("us: microseconds per message, best of the repeats; ratio = checked / bare")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

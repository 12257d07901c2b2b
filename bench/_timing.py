"""What every benchmark of bench/ shares: the timer (the median of synchronised repeats after two warm-up calls) and
the JSON file of its rows. Timings are wall-clock seconds with the device synchronised before and after each call,
so a GPU figure is the kernels' time and not the launch queue's."""

import json
import time


def median_time(fn, device, repeats: int) -> float:
    """The median wall time of ``repeats`` calls of fn() after two warm-up calls, the device synchronised around
    each call."""
    import numpy as np
    import warp as wp

    fn()
    fn()
    ts = []
    for _ in range(max(1, int(repeats))):
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        fn()
        wp.synchronize_device(device)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def write_rows(path, rows, **json_kw) -> None:
    """The rows of a benchmark as a JSON list at path (nothing without a path)."""
    if path:
        with open(path, "w") as fh:
            json.dump(rows, fh, indent=1, **json_kw)

#!/usr/bin/env python3
"""Produce tests/data/filter_reference.json: reference values for src/mocap/filter.rs (SPEC.md §5).

Usage (from the crate root):  python3 tests/data/make_filter_reference.py
Requires numpy and scipy (pip install scipy numpy). Output floats are written with repr(),
so they round-trip exactly.
"""
import json
import os
import sys

import numpy as np
import scipy
from scipy import signal

FPS = 120.0
WN = 0.2


def signal40():
    # sin + step + quadratic, deterministic.
    t = np.arange(40, dtype=float)
    return np.sin(2.0 * np.pi * t / 13.0) + np.where(t >= 20, 0.75, 0.0) + 0.002 * (t - 10.0) ** 2


def signal9():
    return np.array([0.1, -0.3, 0.25, 0.9, 1.4, 1.1, 0.7, 0.72, 0.2])


def signal8():
    # T = 8 is the shortest motion §5 accepts (T-1 = 7 differences > padlen 6).
    return np.array([1.0, 1.2, 1.1, 1.5, 2.3, 2.2, 2.6, 3.0])


def signal11():
    # Savitzky-Golay with the shortest accepted length (window 11).
    t = np.arange(11, dtype=float)
    return np.cos(t / 3.0) + 0.05 * t ** 3 / 10.0


def velocity(q, b, a, smooth):
    """SPEC §5: forward differences, optional filtfilt, prepend d[0], multiply by fps."""
    d = np.diff(q)
    if smooth:
        d = signal.filtfilt(b, a, d, padlen=6)
    return np.concatenate([d[:1], d]) * FPS


def main():
    b, a = signal.butter(2, WN)
    cases = []
    for name, x in [("signal40", signal40()), ("signal9", signal9()),
                    ("signal8", signal8()), ("signal11", signal11())]:
        case = {
            "name": name,
            "x": x.tolist(),
            "filtfilt": signal.filtfilt(b, a, x, padlen=6).tolist(),
            "velocity_smooth": velocity(x, b, a, True).tolist(),
            "velocity_raw": velocity(x, b, a, False).tolist(),
            "savgol_accel": (signal.savgol_filter(x, 11, 3, deriv=2, delta=1.0 / FPS, mode="interp").tolist()
                             if len(x) >= 11 else None),
        }
        cases.append(case)
    out = {
        "description": "Reference values for SPEC.md §5 filters, produced by make_filter_reference.py",
        "scipy_version": scipy.__version__,
        "numpy_version": np.__version__,
        "python_version": sys.version.split()[0],
        "fps": FPS,
        "butter": {"order": 2, "wn": WN, "b": b.tolist(), "a": a.tolist()},
        "cases": cases,
    }
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "filter_reference.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote", path)


if __name__ == "__main__":
    main()

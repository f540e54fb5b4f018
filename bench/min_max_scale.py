"""The latent state's min-max scaling (MuZero appendix G), three ways, forward + backward: the
one-pass ``torch.aminmax`` of a flattened copy (the code before 9753df8), ``amin`` and ``amax`` of
a flattened copy (9753df8), and ``amin`` and ``amax`` over the row's dimensions in place (what
``networks.muzero.min_max_scale`` does now, which keeps a channels-last state channels-last).

Timed in inference mode (what search runs) and forward + backward (what the learner runs).
Shapes: the hidden states of connect4's default (64 x 6 x 7) and MinAtar's (32 x 10 x 10) at a
search batch and a training batch, fp32 and bf16, contiguous and channels-last; each figure is
the median over --repeats of the mean time of --iters calls, the forms taking turns, one thread.

Usage: python bench/min_max_scale.py [--repeats 7] [--iters 50]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from networks.muzero import min_max_scale  # noqa: E402


def aminmax_flat(hidden):
    flat = hidden.flatten(1)
    low, high = torch.aminmax(flat, dim=1, keepdim=True)
    return ((flat - low) / (high - low).clamp_min(1e-5)).view_as(hidden)


def amin_amax_flat(hidden):
    flat = hidden.flatten(1)
    low, high = flat.amin(1, keepdim=True), flat.amax(1, keepdim=True)
    return ((flat - low) / (high - low).clamp_min(1e-5)).view_as(hidden)


FORMS = {"aminmax_flat": aminmax_flat, "amin_amax_flat": amin_amax_flat,
         "in_place_dims": min_max_scale}


def seconds(form, hidden, iters: int, train: bool) -> float:
    """Mean time of one call: in inference mode (search), or forward and backward (learner)."""
    start = time.perf_counter()
    for _ in range(iters):
        if train:
            x = hidden.detach().requires_grad_(True)
            form(x).sum().backward()
        else:
            with torch.inference_mode():
                form(hidden)
    return (time.perf_counter() - start) / iters


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--iters", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    rows = []
    for name, shape in (("connect4", (64, 6, 7)), ("minatar", (32, 10, 10))):
        for batch in (32, 256):
            for dtype in (torch.float32, torch.bfloat16):
                for layout in ("contiguous", "channels_last"):
                    hidden = torch.randn(batch, *shape).to(dtype)
                    if layout == "channels_last":
                        hidden = hidden.contiguous(memory_format=torch.channels_last)
                    reference = FORMS["aminmax_flat"](hidden.float())
                    for form in FORMS.values():  # same values, and a warm-up
                        assert torch.allclose(form(hidden.float()), reference)
                        seconds(form, hidden, 3, True)
                    for mode in ("search", "train"):
                        times = {key: [] for key in FORMS}
                        for _ in range(args.repeats):
                            for key, form in FORMS.items():
                                times[key].append(seconds(form, hidden, args.iters,
                                                          mode == "train"))
                        us = {key: round(statistics.median(t) * 1e6, 1)
                              for key, t in times.items()}
                        row = {"state": name, "batch": batch, "dtype": str(dtype).split(".")[1],
                               "layout": layout, "mode": mode, "microseconds": us,
                               "aminmax_over_in_place": round(us["aminmax_flat"]
                                                              / us["in_place_dims"], 2)}
                        rows.append(row)
                        print(f"{name:>8} [{batch:>3}, {'x'.join(map(str, shape))}] "
                              f"{row['dtype']:>8} {layout:>13} {mode:>6}: "
                              + "  ".join(f"{key} {value:>8.1f} us" for key, value in us.items()),
                              flush=True)
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()

"""Contact sheets of the bundled starter library, for eyeballing the keyframed motions.

For every motion: a side view (the character's forward +Z to the right) and a front view (as
seen by someone facing the character: its left, +X, on the right) of a few frames, each centred
on the pelvis, and a strobe of the whole take in world coordinates (side view) so that travel,
jumps and falls show. Left limbs blue, right limbs red. Also prints per-motion figures: frames,
duration, horizontal travel, pelvis height range, lowest foot.

The columns are the motion's keyframes when it has at most 8 (else evenly spaced frames).
``starter_overview.png`` shows every motion's most distinctive frame on one sheet.

Usage: python bench/render_starter.py [--out tests/screenshots] [--frames 6] [NAME ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

try:
    import matplotlib
except ImportError:  # not a dependency of sketchanim: this script is a developer's tool
    raise SystemExit("render_starter.py needs matplotlib: pip install matplotlib") from None

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, CANONICAL_PARENTS  # noqa: E402
from sketchanim.storage.starter import load_spec, starter_clip, starter_names  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _colour(j: int) -> str:
    n = CANONICAL_NAMES[j]
    return "tab:blue" if n.startswith("l_") else "tab:red" if n.startswith("r_") else "black"


def _draw(ax, pos: np.ndarray, h: int, v: int, alpha: float = 1.0, lw: float = 2.0) -> None:
    """Stick figure of ``pos [18, 3]`` projected on axes ``h`` (horizontal) and ``v``."""
    for j, p in enumerate(CANONICAL_PARENTS):
        if p >= 0:
            ax.plot([pos[p, h], pos[j, h]], [pos[p, v], pos[j, v]], color=_colour(j), lw=lw, alpha=alpha)
    hd = pos[CANONICAL_INDEX["head"]]
    ax.add_patch(plt.Circle((hd[h], hd[v]), 0.08, fill=False, color="black", lw=lw, alpha=alpha))


def render(name: str, out: Path, n_frames: int) -> Path:
    clip = starter_clip(name)
    pos = clip.positions
    # The keyframes themselves when there are few, else evenly spaced frames.
    keys = np.unique([min(int(round(k.t * clip.fps)), clip.n_frames - 1) for k in load_spec(name).keys])
    if len(keys) <= max(n_frames, 8):
        idx = keys
    else:
        idx = np.unique(np.linspace(0, clip.n_frames - 1, n_frames).round().astype(int))
    fig = plt.figure(figsize=(2.2 * len(idx), 7.6))
    gs = fig.add_gridspec(3, len(idx), height_ratios=[1, 1, 0.9])
    for c, f in enumerate(idx):
        centre = pos[f, 0]
        for r, (h, label) in enumerate(((2, "side"), (0, "front"))):
            ax = fig.add_subplot(gs[r, c])
            _draw(ax, pos[f], h, 1)
            ax.axhline(0.0, color="0.6", lw=1)
            ax.set_xlim(centre[h] - 0.9, centre[h] + 0.9)
            ax.set_ylim(-0.05, 2.1)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(f"f{f} t={f / clip.fps:.2f}s\nz={centre[2]:.2f} x={centre[0]:.2f}", fontsize=7)
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
    ax = fig.add_subplot(gs[2, :])
    strobe = np.unique(np.linspace(0, clip.n_frames - 1, 3 * n_frames).round().astype(int))
    for k, f in enumerate(strobe):
        _draw(ax, pos[f], 2, 1, alpha=0.25 + 0.75 * k / max(len(strobe) - 1, 1), lw=1.2)
    ax.axhline(0.0, color="0.6", lw=1)
    lo, hi = pos[:, :, 2].min(), pos[:, :, 2].max()
    mid, half = 0.5 * (lo + hi), max(0.5 * (hi - lo) + 0.2, 1.2)
    ax.set_xlim(mid - half, mid + half)
    ax.set_aspect("equal")
    ax.set_ylim(-0.05, 2.1)
    ax.set_xlabel("world z (m), side view strobe", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.suptitle(f"starter:{name}  ({clip.n_frames} frames, {clip.duration:.2f} s)", fontsize=10)
    fig.tight_layout()
    path = out / f"starter_{name}.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def overview(names: list[str], out: Path) -> Path:
    """One sheet: for each motion, its frame farthest from standing at rest, side and front views."""
    cols = 4
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, 2 * cols, figsize=(2.0 * 2 * cols, 2.6 * rows))
    for ax in axes.flat:
        ax.set_axis_off()
    for i, name in enumerate(names):
        clip = starter_clip(name)
        pos = clip.positions
        rel = pos - pos[:, :1] * np.array([1.0, 0.0, 1.0])
        f = int(np.argmax(np.linalg.norm(rel - rel[:1], axis=-1).mean(axis=-1)))
        for k, (h, label) in enumerate(((2, "side"), (0, "front"))):
            ax = axes.flat[2 * i + k]
            ax.set_axis_on()
            _draw(ax, pos[f], h, 1)
            ax.axhline(0.0, color="0.6", lw=1)
            c = pos[f, 0, h]
            ax.set_xlim(c - 0.9, c + 0.9)
            ax.set_ylim(-0.05, 2.1)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name} f{f} ({label})", fontsize=7)
    fig.suptitle("starter library: the most distinctive frame of each motion", fontsize=10)
    fig.tight_layout()
    path = out / "starter_overview.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def summary(name: str) -> str:
    clip = starter_clip(name)
    p = clip.positions
    feet = p[:, [CANONICAL_INDEX["l_foot"], CANONICAL_INDEX["r_foot"]], 1]
    travel = p[-1, 0, [0, 2]] - p[0, 0, [0, 2]]
    speed = np.linalg.norm(travel) / clip.duration
    return (
        f"{name:12s} frames={clip.n_frames:4d} dur={clip.duration:5.2f}s travel(x,z)=({travel[0]:+.2f},{travel[1]:+.2f}) m "
        f"speed={speed:4.2f} m/s pelvis_y=[{p[:, 0, 1].min():.2f},{p[:, 0, 1].max():.2f}] "
        f"lowest_foot={feet.min():+.3f} head_min={p[:, CANONICAL_INDEX['head'], 1].min():.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="motions to render (default: all)")
    ap.add_argument("--out", type=Path, default=REPO / "tests" / "screenshots")
    ap.add_argument("--frames", type=int, default=6)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    names = args.names or starter_names()
    for name in names:
        path = render(name, args.out, args.frames)
        print(summary(name), "->", path.relative_to(REPO) if path.is_relative_to(REPO) else path)
    print("overview ->", overview(names, args.out))


if __name__ == "__main__":
    main()

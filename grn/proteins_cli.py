"""``grn proteins``: look at protein encodings (§3.1.3, §5.2, §5.3) and their §5.5 statistics.

    grn proteins show fractal -0.7386,0.2633,0.9506 [--json] [--png F]   one protein as text / JSON / PNG
    grn proteins show landscape 10,200,0,127,100,40 [--length 224]      (p1, p2, h1, h2, pb, wb)
    grn proteins show mondrian 0,1,5,50,100,17 [--portions 1]           (op, then d, p, v1, v2, pb per portion)
    grn proteins show fractal seeds --png F                             the ten pre-evolved proteins (Fig. 3.5)
    grn proteins stats landscape [--samples 100000] [--seed 0] [--json] [--png-dir DIR]   Figs. 5.8-5.12

Pixels are printed row-major (row j holds pixels j*15 ... j*15 + 14); 0 is black, 127 white. A malformed
definition exits with status 2 and a message naming the problem. matplotlib (the [plot] extra) is needed only
for the PNG options.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from grn.figures import figure, save_png
from grn.parser import OneLineParser
from models import proteins as P
from models.proteins import ENCODINGS

__all__ = ["add_commands", "cmd_show", "cmd_stats", "parse_params"]


class _Parser(OneLineParser):
    """Treats "-0.73,0.26,0.95" as a value, not an option (argparse only knows plain negative numbers)."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def _fail(msg: str) -> int:
    print(f"grn proteins: {msg}", file=sys.stderr)
    return 2


def parse_params(text: str) -> list[float]:
    """Comma-separated numbers -> floats.

    Raises:
        ValueError: an empty list or an item that is not a number."""
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise ValueError(f"PARAMS must be comma-separated numbers, got {text!r}")
    out = []
    for t in items:
        try:
            out.append(float(t))
        except ValueError:
            raise ValueError(f"PARAMS item {t!r} is not a number (in {text!r})") from None
    return out


def _portions(code: int, n: int, given: int | None) -> int:
    if code != P.ENC_MONDRIAN:
        return 1 if given is None else given
    if given is not None:
        return given
    if n < 6 or (n - 1) % 5:
        raise ValueError(f"a Mondrian protein takes 1 + 5K parameters (op, then d, p, v1, v2, pb per portion), "
                         f"got {n}")
    return (n - 1) // 5


def _check_length(code: int, length: int) -> None:
    if length != P.PIXELS and code != P.ENC_LANDSCAPE:
        raise ValueError(f"--length {length}: only landscape proteins have another length (224 in IMRO, §7.1)")
    if not 2 <= length <= P.PIXELS:
        raise ValueError(f"--length must be in [2, {P.PIXELS}], got {length}")


def _grid(pixels: np.ndarray) -> str:
    rows = [pixels[k:k + 15] for k in range(0, len(pixels), 15)]
    return "\n".join(" ".join(f"{int(v):3d}" for v in row) for row in rows)


def _plain(code: int, params: np.ndarray, portions: int) -> list:
    r = P.rules(code, portions)
    return [int(v) if r.integer[k] else float(v) for k, v in enumerate(params)]


def _draw(ax, pixels: np.ndarray, title: str | None = None) -> None:
    img = np.full(225, np.nan)
    img[:len(pixels)] = pixels
    ax.imshow(img.reshape(15, 15), cmap="gray", vmin=0, vmax=127, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def _png_one(path: str, label: str, code: int, pixels: np.ndarray) -> None:
    if code == P.ENC_LANDSCAPE:     # Fig. 5.7: the one-dimensional array and its 15 x 15 view
        fig = figure((7.0, 2.6))
        gs = fig.add_gridspec(1, 2, width_ratios=[2.4, 1])
        ax = fig.add_subplot(gs[0])
        ax.imshow(pixels[None, :], cmap="gray", vmin=0, vmax=127, aspect="auto", interpolation="nearest",
                  extent=(-0.5, len(pixels) - 0.5, 0, 127))
        ax.plot(np.arange(len(pixels)), pixels, color="tab:red", lw=1)
        ax.set_xlim(-0.5, len(pixels) - 0.5)
        ax.set_ylim(0, 130)
        ax.set_xlabel("position")
        ax.set_ylabel("pixel value")
        _draw(fig.add_subplot(gs[1]), pixels)
        fig.suptitle(label, fontsize=9)
    else:
        fig = figure((2.6, 2.8))
        _draw(fig.add_subplot(1, 1, 1), pixels, label)
    save_png(fig, path)


def _show_seeds(args) -> int:
    if args.encoding != "fractal":
        return _fail("'seeds' exist for the fractal encoding only (§3.1.3)")
    maps = [P.bitmap("fractal", s) for s in P.FRACTAL_SEEDS]
    if args.png:
        try:
            fig = figure((10.0, 4.4))
            for k, (s, m) in enumerate(zip(P.FRACTAL_SEEDS, maps)):
                _draw(fig.add_subplot(2, 5, k + 1), m, f"{k}: ({s[0]:.3f}, {s[1]:.3f}, {s[2]:.3f})")
            fig.suptitle("The ten pre-evolved fractal proteins (Fig. 3.5)", fontsize=10)
            save_png(fig, args.png)
        except ImportError:
            return _fail("--png needs matplotlib: pip install 'grn-control[plot]'")
        except OSError as exc:
            return _fail(f"cannot write {args.png}: {exc}")
    if args.json:
        print(json.dumps({"encoding": "fractal", "seeds": [
            {"params": s.tolist(), "pixels": m.tolist()} for s, m in zip(P.FRACTAL_SEEDS, maps)]}))
    elif not args.png:
        for k, (s, m) in enumerate(zip(P.FRACTAL_SEEDS, maps)):
            print(f"# seed {k}: x={s[0]} y={s[1]} z={s[2]}  ({int((m == 0).sum())} black pixels)")
            print(_grid(m))
    return 0


def cmd_show(args) -> int:
    if args.params.strip().lower() == "seeds":
        return _show_seeds(args)
    code = P.ENCODINGS[args.encoding]
    try:
        values = parse_params(args.params)
        portions = _portions(code, len(values), args.portions)
        _check_length(code, args.length)
        params = P.validate(code, values, portions, args.length)
        pixels = P.bitmap(code, params, portions, args.length)
    except ValueError as exc:
        return _fail(str(exc))
    names = P.param_names(code, portions)
    plain = _plain(code, params, portions)
    label = f"{args.encoding}-{portions}" if code == P.ENC_MONDRIAN else args.encoding
    if args.png:
        try:
            _png_one(args.png, f"{label} ({', '.join(f'{n}={v:g}' for n, v in zip(names, plain))})", code, pixels)
        except ImportError:
            return _fail("--png needs matplotlib: pip install 'grn-control[plot]'")
        except OSError as exc:
            return _fail(f"cannot write {args.png}: {exc}")
    if args.json:
        print(json.dumps({"encoding": args.encoding, "portions": portions, "length": args.length,
                          "params": plain, "pixels": pixels.tolist()}))
    else:
        print(f"# {label}: " + " ".join(f"{n}={v:g}" for n, v in zip(names, plain))
              + f"  ({int((pixels == 0).sum())} black of {len(pixels)})")
        print(_grid(pixels))
    return 0


_BANDS = ((0, 0), (1, 31), (32, 63), (64, 95), (96, 126), (127, 127))


def _table(st, label: str, seconds: float) -> str:
    lines = [f"{label}: {st.samples} random proteins ({seconds:.2f} s)",
             f"  mean black fraction        {st.mean_black_fraction:8.4f}",
             f"  proteins with no black     {st.no_black_fraction:8.4f}",
             f"  proteins fully black       {st.all_black_fraction:8.4f}",
             f"  black pixels > 157         {st.black_counts[158:].sum():8.4f}",
             "  pixel values:"]
    for lo, hi in _BANDS:
        name = f"{lo}" if lo == hi else f"{lo}-{hi}"
        lines.append(f"    {name:>8}                 {st.values[lo:hi + 1].sum():8.4f}")
    return "\n".join(lines)


def _stats_figures(st, label: str, out: Path) -> list[Path]:
    """Figs. 5.8-5.12: (a) a black-to-white gradient in which each shade takes a width proportional to its
    share of all pixels (Mondrian: the average protein beside it), (b) the non-black value distribution,
    (c) the distribution of black pixels per protein."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    cdf = np.cumsum(st.values)
    strip = np.searchsorted(cdf, (np.arange(1000) + 0.5) / 1000.0).clip(0, 127)
    mondrian = st.encoding == P.ENC_MONDRIAN
    fig = figure((7.0, 1.8) if mondrian else (6.0, 1.2))
    if mondrian:
        gs = fig.add_gridspec(1, 2, width_ratios=[1, 4])
        _draw(fig.add_subplot(gs[0]), st.mean_protein, "average protein")
        ax = fig.add_subplot(gs[1])
    else:
        ax = fig.add_subplot(1, 1, 1)
    ax.imshow(strip[None, :], cmap="gray", vmin=0, vmax=127, aspect="auto", interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{label}: pixel values, each shade's width proportional to its frequency", fontsize=9)
    files.append(out / f"{label}-a-gradient.png")
    save_png(fig, files[-1])

    fig = figure((6.0, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    ax.bar(np.arange(1, 128), st.nonblack, width=1.0, color="0.3")
    ax.set_xlim(0.5, 127.5)
    ax.set_xlabel("pixel value")
    ax.set_ylabel("proportion of non-black pixels")
    ax.set_title(f"{label}: non-black pixel values", fontsize=9)
    files.append(out / f"{label}-b-nonblack.png")
    save_png(fig, files[-1])

    fig = figure((6.0, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    ax.bar(np.arange(st.length + 1), st.black_counts, width=1.0, color="0.3")
    ax.set_xlim(-0.5, st.length + 0.5)
    ax.set_xlabel("black pixels per protein")
    ax.set_ylabel("proportion of proteins")
    ax.set_title(f"{label}: black pixels per protein", fontsize=9)
    files.append(out / f"{label}-c-blacks.png")
    save_png(fig, files[-1])
    return files


def cmd_stats(args) -> int:
    code = P.ENCODINGS[args.encoding]
    portions = args.portions if args.portions is not None else 1
    if args.samples < 1:
        return _fail(f"--samples must be at least 1, got {args.samples}")
    if portions < 1:
        return _fail(f"--portions must be at least 1, got {portions}")
    try:
        _check_length(code, args.length)
    except ValueError as exc:
        return _fail(str(exc))
    label = f"{args.encoding}-{portions}" if code == P.ENC_MONDRIAN else args.encoding
    t0 = time.perf_counter()
    st = P.sample_statistics(code, portions, np.random.default_rng(args.seed), args.samples, args.length)
    seconds = time.perf_counter() - t0
    files = []
    if args.png_dir:
        try:
            files = _stats_figures(st, label, Path(args.png_dir))
        except ImportError:
            return _fail("--png-dir needs matplotlib: pip install 'grn-control[plot]'")
        except OSError as exc:
            return _fail(f"cannot write figures to {args.png_dir}: {exc}")
    if args.json:
        d = st.as_dict()
        d.update(encoding=args.encoding, seed=args.seed, seconds=seconds, figures=[str(f) for f in files])
        print(json.dumps(d))
    else:
        print(_table(st, label, seconds))
        for f in files:
            print(f)
    return 0


def add_commands(sub) -> None:
    """Add ``proteins show`` and ``proteins stats`` to the ``grn`` subcommands ``sub``."""
    pr = sub.add_parser("proteins", help="show protein encodings and their statistics (§3.1.3, §5.2-5.5)",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    psub = pr.add_subparsers(dest="proteins_command", required=True, parser_class=_Parser)

    sh = psub.add_parser("show", help="one protein's bitmap as text, JSON or PNG")
    sh.add_argument("encoding", choices=list(ENCODINGS))
    sh.add_argument("params", help="comma-separated definition: fractal x,y,z; landscape p1,p2,h1,h2,pb,wb; "
                                   "mondrian op,d,p,v1,v2,pb[,d,p,v1,v2,pb...]; or 'seeds' (fractal)")
    sh.add_argument("--portions", type=int, help="Mondrian portions (default: from the parameter count)")
    sh.add_argument("--length", type=int, default=225, help="pixels (landscape in IMRO: 224, §7.1)")
    sh.add_argument("--json", action="store_true", help="print one JSON object {encoding, params, pixels}")
    sh.add_argument("--png", metavar="FILE", help="draw it greyscale (Figs. 3.5, 5.13)")
    sh.set_defaults(func=cmd_show)

    st = psub.add_parser("stats", help="§5.5 statistics of random proteins (Figs. 5.8-5.12)")
    st.add_argument("encoding", choices=list(ENCODINGS))
    st.add_argument("--portions", type=int, help="Mondrian portions (default 1)")
    st.add_argument("--samples", type=int, default=100000, help="random proteins to draw")
    st.add_argument("--seed", type=int, default=0, help="seed of the random proteins")
    st.add_argument("--length", type=int, default=225, help="pixels (landscape in IMRO: 224, §7.1)")
    st.add_argument("--json", action="store_true", help="print the statistics as one JSON object")
    st.add_argument("--png-dir", metavar="DIR", help="write the three figures (a, b, c) of Figs. 5.8-5.12 here")
    st.set_defaults(func=cmd_stats)

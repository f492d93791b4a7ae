"""``eigengrad demo``: the paper's figure 2 on a non-uniform sphere.

Eigen-gradients of f = (sin 5x + 5)(y^3 + 5) e^z on about 2000 non-uniformly sampled points
of the unit sphere, from one spectral basis at several numbers of eigenvectors; a table of
magnitude and angle errors against the exact surface gradient and against the quadratic fit,
and two PNG figures in the output folder.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from . import shapes
from .baselines import fit_gradient
from .gradient import eigen_gradient
from .reproduce import gradient_errors
from .spectrum import SpectralBasis

__all__ = ["run_demo", "main"]

SCALES = (5, 10, 20, 50, 100, 300)


def run_demo(n_points: int = 2000, seed: int = 0, scales=SCALES, output_dir: str = ".",
             pictures: bool = True, out=sys.stdout) -> dict:
    """Compute the figure-2 sequence; returns the table rows and the written file names.

    Parameters
    ----------
    n_points : int, optional
        Points sampled on the unit sphere (more than ``max(scales)``).
    seed : int, optional
        The random sampling.
    scales : sequence of int, optional
        Numbers of eigenvectors K1 of the sequence; the basis has ``max(scales)``.
    output_dir : str, optional
        Folder for the two PNG figures.
    pictures : bool, optional
        Write the figures (needs matplotlib).
    out : file-like, optional
        Where the table is printed.

    Returns
    -------
    dict
        ``"rows"``: (name, errors) pairs, one per scale and one for the quadratic fit, the
        errors as :func:`eigengrad.reproduce.gradient_errors` gives them; ``"files"``: the PNG
        files written.

    Examples
    --------
    A small run without pictures:

    >>> import io
    >>> result = run_demo(n_points=300, scales=(5, 10), pictures=False, out=io.StringIO())
    >>> [name for name, _ in result["rows"]], result["files"]
    (['eigen, 5 eigenvectors', 'eigen, 10 eigenvectors', 'quadratic fit, k = 15'], [])

    The full demonstration (2000 points, six scales, two figures) takes longer than a doctest
    should; ``make demo`` runs it:

    >>> result = run_demo(output_dir="pictures")                     # doctest: +SKIP
    >>> [os.path.basename(name) for name in result["files"]]          # doctest: +SKIP
    ['eigengrad_demo_field.png', 'eigengrad_demo_errors.png']
    """
    t0 = time.perf_counter()
    p = shapes.sample_sphere(n_points, "polar", seed)
    fn = shapes.FUNCTIONS["f3"]
    f, truth = fn.value(p), shapes.surface_gradient(fn, p)
    basis = SpectralBasis.from_points(p, n_eigs=max(scales))
    t_basis = time.perf_counter() - t0
    rows = []
    fields = {}
    for k1 in scales:
        g = eigen_gradient(basis, f, n_function=k1)
        fields[k1] = g
        rows.append((f"eigen, {k1} eigenvectors", gradient_errors(g, truth)))
    rows.append(("quadratic fit, k = 15", gradient_errors(fit_gradient(p, f, k=15), truth)))
    print(f"eigengrad demo: {n_points} non-uniform points on the unit sphere, "
          f"f = (sin 5x + 5)(y^3 + 5) e^z; basis of {basis.n_eigs} eigenpairs in {t_basis:.1f} s", file=out)
    print(f"{'estimate':<28} {'magnitude err %':>16} {'median angle':>13} {'mean angle':>11}", file=out)
    for name, e in rows:
        print(f"{name:<28} {e['magnitude']:16.2f} {e['median_angle']:13.2f} {e['mean_angle']:11.2f}", file=out)
    files = []
    if pictures:
        files = _figures(p, fields, rows, scales, output_dir)
        for name in files:
            print(f"wrote {name}", file=out)
    print(f"done in {time.perf_counter() - t0:.1f} s", file=out)
    return {"rows": rows, "files": files}


def _figures(p, fields, rows, scales, output_dir):
    try:
        import matplotlib
    except ImportError:
        raise ValueError("the demo's pictures need matplotlib: pip install 'eigengrad[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .figures import draw_result
    from .fileio import atomic_output

    shown = [k for k in (300, 20, 5) if k in fields] or list(fields)[:3]
    fig = plt.figure(figsize=(4.2 * len(shown), 4.4))
    for i, k in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), i + 1, projection="3d")
        # The command's renderer: near hemisphere over a faint far one, arrows where seen.
        draw_result(ax, p, gradient=fields[k], up="z", n_arrows=250, colorbar=False,
                    title=f"{k} eigenvectors")
    fig.suptitle("eigen-gradient of (sin 5x + 5)(y^3 + 5) e^z, coloured by magnitude")
    field_png = os.path.join(output_dir, "eigengrad_demo_field.png")
    with atomic_output(field_png) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    eig = [e for name, e in rows if name.startswith("eigen")]
    fit = rows[-1][1]
    for a, key, label in ((ax[0], "magnitude", "magnitude error (%)"), (ax[1], "mean_angle", "mean angle error (deg)")):
        a.plot(scales, [e[key] for e in eig], "o-", label="eigen-gradient")
        a.axhline(fit[key], color="C1", ls="--", label="quadratic fit (k = 15)")
        a.set_xscale("log")
        a.set_xlabel("number of eigenvectors")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend()
    fig.tight_layout()
    err_png = os.path.join(output_dir, "eigengrad_demo_errors.png")
    with atomic_output(err_png) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return [field_png, err_png]


def main(argv=None) -> int:
    """``eigengrad demo``: print the table and write the figures.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``eigengrad demo``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 (bad arguments exit with status 2, as argparse does).

    Examples
    --------
    Takes longer than a doctest should; ``make demo`` runs it:

    >>> main(["--output-dir", "pictures"])                            # doctest: +SKIP
    0
    """
    parser = argparse.ArgumentParser(prog="eigengrad demo", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2000, help="points on the sphere")
    parser.add_argument("--seed", type=int, default=0, help="random sampling")
    parser.add_argument("--output-dir", default=".", help="folder for the PNG figures")
    parser.add_argument("--no-pictures", action="store_true", help="print the table only")
    args = parser.parse_args(argv)
    if args.points < max(SCALES) + 1:
        parser.error(f"--points must be more than {max(SCALES)}, got {args.points}")
    run_demo(args.points, args.seed, SCALES, args.output_dir, not args.no_pictures)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The report's figures: one function per figure, each writes one PNG (matplotlib, Agg).

Figures are built on `matplotlib.figure.Figure` directly (no pyplot, no
global state) and written atomically.  Inputs are plain arrays and dicts.
"""

from __future__ import annotations

import numpy as np

from pipeline.atomic import write_with

DPI = 110


def _figure(w: float = 6.4, h: float = 4.4):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> None:
    write_with(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))


def convergence(history: dict, path, claim: dict | None = None) -> None:
    """Best and mean (+- std) fitness per generation (history.csv)."""
    g, best, mean, std = (history[k] for k in ("generation", "best", "mean", "std"))
    fig = _figure()
    ax = fig.add_subplot()
    ax.fill_between(g, mean - std, mean + std, alpha=0.2, color="C0", label="mean +- std")
    ax.plot(g, mean, color="C0", lw=1)
    ax.plot(g, best, color="C3", lw=1.5, label="best (selection fitness)")
    if claim is not None:
        ax.axhline(claim["efficiency"], color="k", ls="--", lw=1,
                   label=f"re-traced best {claim['efficiency']:.4f}")
    ax.set_xlabel("generation")
    ax.set_ylabel("efficiency")
    ax.set_title("convergence")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    _save(fig, path)


def height_map(hf, path, title: str = "optimised heightfield", sensor=None) -> None:
    """Heights z(x, y) as a colour map, mm; `sensor`: one (face, rect) or a list of them."""
    fig = _figure(6.4, 4.8)
    ax = fig.add_subplot()
    m = ax.pcolormesh(hf.x, hf.y, hf.z, shading="gouraud", cmap="viridis")
    ax.contour(hf.x, hf.y, hf.z, levels=10, colors="w", linewidths=0.4, alpha=0.6)
    fig.colorbar(m, ax=ax, label="z (mm)")
    if sensor is not None:
        _draw_sensor_2d(ax, sensor)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    _save(fig, path)


def _draw_sensor_2d(ax, sensor) -> None:
    sensors = [sensor] if isinstance(sensor[0], str) else list(sensor)
    label = "sensor"
    for face, (u0, u1, v0, v1) in sensors:
        if face == "window":
            ax.plot([u0, u1, u1, u0, u0], [v0, v0, v1, v1, v0], color="r", lw=1.2, label=label)
            label = None


def surface_3d(hf, path, height: float, title: str = "optimised heightfield (3D)") -> None:
    """The heightfield as a 3D surface in the box (optical face seen from below)."""
    import mpl_toolkits.mplot3d  # noqa: F401 - registers the 3d projection

    fig = _figure(6.4, 5.0)
    ax = fig.add_subplot(projection="3d")
    X, Y = np.meshgrid(hf.x, hf.y)
    step = max(1, max(hf.x.size, hf.y.size) // 64)
    ax.plot_surface(X[::step, ::step], Y[::step, ::step], hf.z[::step, ::step], cmap="viridis",
                    linewidth=0, antialiased=True, rstride=1, cstride=1)
    ax.set_zlim(0, height)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.view_init(elev=-25, azim=-60)
    ax.set_title(title)
    _save(fig, path)


def before_after(initial, final, path, labels=("initial best", "optimised")) -> None:
    """Two height maps on one colour scale and their middle profiles."""
    fig = _figure(10.0, 4.2)
    axes = fig.subplots(1, 3)
    lo = min(initial.z.min(), final.z.min())
    hi = max(initial.z.max(), final.z.max())
    for ax, hf, label in zip(axes[:2], (initial, final), labels):
        m = ax.pcolormesh(hf.x, hf.y, hf.z, shading="gouraud", cmap="viridis", vmin=lo, vmax=hi)
        ax.set_aspect("equal")
        ax.set_title(label)
        ax.set_xlabel("x (mm)")
    axes[0].set_ylabel("y (mm)")
    fig.colorbar(m, ax=axes[:2], label="z (mm)", shrink=0.8)
    ax = axes[2]
    for hf, label, c in ((initial, labels[0], "C1"), (final, labels[1], "C0")):
        j = hf.y.size // 2
        ax.plot(hf.x, hf.z[j], color=c, label=f"{label}, y = {hf.y[j]:.0f} mm")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title("profile")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, path)


def efficiency_histogram(eff: np.ndarray, photons: int, path) -> dict:
    """Histogram of the efficiency over repeated measurements (the paper's "histoefficiency").

    Returns the statistics shown: mean, std, and the binomial std at the mean.
    """
    eff = np.asarray(eff, dtype=np.float64)
    mean, std = float(eff.mean()), float(eff.std(ddof=1)) if eff.size > 1 else 0.0
    binom = float(np.sqrt(max(mean * (1 - mean), 0.0) / photons))
    fig = _figure()
    ax = fig.add_subplot()
    bins = max(8, min(40, eff.size // 5))
    ax.hist(eff, bins=bins, density=True, color="C0", alpha=0.7,
            label=f"{eff.size} repeats of {photons} photons")
    if binom > 0:
        xs = np.linspace(eff.min() - binom, eff.max() + binom, 200)
        ax.plot(xs, np.exp(-0.5 * ((xs - mean) / binom) ** 2) / (binom * np.sqrt(2 * np.pi)),
                color="C3", label=f"binomial, sigma = {binom:.4f}")
    ax.set_xlabel("efficiency")
    ax.set_ylabel("density")
    ax.set_title(f"efficiency of one surface: mean {mean:.4f}, std {std:.4f}")
    ax.legend()
    _save(fig, path)
    return {"repeats": int(eff.size), "photons": int(photons), "mean": mean, "std": std,
            "binomial_std": binom}


def reflections_histogram(hist: np.ndarray, path, mesh_hist=None) -> None:
    """Detected photons by number of reflections before detection (fractions)."""
    hist = np.asarray(hist, dtype=np.float64)
    fig = _figure()
    ax = fig.add_subplot()
    k = np.arange(hist.size)
    ax.bar(k - 0.2, hist / max(hist.sum(), 1), width=0.4, color="C0", label="kernel, optimised surface")
    if mesh_hist is not None:
        mh = np.asarray(mesh_hist, dtype=np.float64)
        ax.bar(np.arange(mh.size) + 0.2, mh / max(mh.sum(), 1), width=0.4, color="C2",
               label="mesh engine, exported part (verify.json)")
    last = int(np.flatnonzero(hist)[-1]) if hist.any() else 0
    ax.set_xlim(-0.7, max(last, 3) + 0.7)
    ax.set_xlabel("reflections before detection")
    ax.set_ylabel("fraction of detected photons")
    ax.set_title("reflection counts")
    ax.legend()
    _save(fig, path)


def photon_paths(paths: list, hf, box, sensor_corners: np.ndarray, path) -> None:
    """A few photon paths in the box: detected green, others grey; the surface as a mesh.

    paths : list of ((m, 3) points, detected: bool)
    sensor_corners : (4, 3) corners of one sensor, or (k, 4, 3) of several
    """
    import mpl_toolkits.mplot3d  # noqa: F401

    W, D, H = box.width, box.depth, box.height
    fig = _figure(7.0, 5.6)
    ax = fig.add_subplot(projection="3d")
    X, Y = np.meshgrid(hf.x, hf.y)
    step = max(1, max(hf.x.size, hf.y.size) // 24)
    ax.plot_wireframe(X[::step, ::step], Y[::step, ::step], hf.z[::step, ::step],
                      color="0.6", linewidth=0.3)
    for x0, x1, y0, y1 in ((0, W, 0, 0), (0, W, D, D), (0, 0, 0, D), (W, W, 0, D)):
        ax.plot([x0, x1], [y0, y1], [0, 0], color="k", lw=0.8)
        ax.plot([x0, x1], [y0, y1], [H, H], color="k", lw=0.4, ls=":")
    for x, y in ((0, 0), (W, 0), (W, D), (0, D)):
        ax.plot([x, x], [y, y], [0, H], color="k", lw=0.4, ls=":")
    corners = np.asarray(sensor_corners, dtype=np.float64).reshape(-1, 4, 3)
    for k, quad in enumerate(corners):
        c = np.vstack([quad, quad[:1]])
        ax.plot(c[:, 0], c[:, 1], c[:, 2], color="r", lw=2, label="sensor" if k == 0 else None)
    detected = 0
    for pts, outcome in paths:
        ok = bool(outcome)
        detected += ok
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="C2" if ok else "0.3",
                lw=0.9 if ok else 0.6, alpha=0.9 if ok else 0.5)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_zlim(0, H)
    ax.set_title(f"{len(paths)} photon paths ({detected} detected, green)")
    ax.legend(loc="upper left")
    _save(fig, path)


#: Fates in the order drawn, with the label of each bar.
FATE_BARS = (("detected", "detected"), ("escaped.window", "escaped: window"), ("escaped.gap", "escaped: gaps"),
             ("absorbed.reflector", "absorbed: reflector"), ("absorbed.walls", "absorbed: walls"),
             ("absorbed.window", "absorbed: window"), ("absorbed.sensors", "absorbed: sensors"),
             ("absorbed.guide", "absorbed: guide"), ("lost_at_cap", "lost at the cap"))


def _fate_value(fates: dict, key: str) -> int:
    if key == "detected":
        return int(fates["detected"]["total"])
    if "." in key:
        group, name = key.split(".")
        return int(fates[group][name])
    return int(fates[key])


def where_the_light_goes(series: dict, path) -> None:
    """Where every photon ends, as fractions: one bar group per fate, one bar per series.

    series : {label: fates dict (`Fates.to_dict`)}, e.g. the kernel on the
        surface and the mesh engine on the exported part.
    """
    fig = _figure(7.2, 4.4)
    ax = fig.add_subplot()
    keys = [k for k, _ in FATE_BARS]
    labels = [name for _, name in FATE_BARS]
    width = 0.8 / max(len(series), 1)
    for j, (label, fates) in enumerate(series.items()):
        n = max(int(fates["photons"]), 1)
        frac = np.array([_fate_value(fates, k) / n for k in keys])
        x = np.arange(len(keys)) + (j - (len(series) - 1) / 2) * width
        ax.barh(x, frac, height=width, color=f"C{j}", label=label)
        for xi, f in zip(x, frac):
            if f > 0:
                ax.text(f, xi, f" {100 * f:.2f} %", va="center", fontsize=7)
    ax.set_yticks(np.arange(len(keys)), labels)
    ax.invert_yaxis()
    ax.set_xlabel("fraction of the photons")
    ax.set_xlim(0, 1.15)
    ax.set_title("where the light goes")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3, axis="x")
    _save(fig, path)


def tolerance_curves(doc: dict, path, min_efficiency: float = 0.0) -> None:
    """Efficiency (+- paired error) against each tolerance of a tolerance analysis (tolerance.json).

    One panel per kind; the nominal part is the point at the design's value
    (0 for the offsets, tilts, warp and layers); the random parts' p5 and
    median are drawn across every panel; `min_efficiency`, when set, as a line.
    """
    import math

    nominal = doc["nominal"]["efficiency"]
    kinds = list(dict.fromkeys(c["kind"] for c in doc["cases"]))
    n = max(len(kinds), 1)
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig = _figure(3.0 * cols + 0.6, 2.6 * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    base = {"diffuse": None, "reflectivity": None}
    for ax, kind in zip(axes, kinds):
        cases = [c for c in doc["cases"] if c["kind"] == kind]
        at = base.get(kind, 0.0)
        if at is None:   # the finish cases start from the design's value: the nominal sits there
            at = cases[0]["value"] - (cases[1]["value"] - cases[0]["value"]) if len(cases) > 1 else None
        pts = [(c["value"], c["efficiency"], c["difference_stderr"]) for c in cases]
        if at is not None:
            pts.append((at, nominal, 0.0))
        pts.sort()
        x, y, e = (np.array(v) for v in zip(*pts))
        ax.errorbar(x, y, yerr=e, marker="o", ms=4, lw=1.2, capsize=2, color="C0")
        ax.axhline(nominal, color="k", lw=0.8, ls=":", label="nominal")
        if doc.get("p5") is not None:
            ax.axhspan(doc["p5"], doc["median"], color="C1", alpha=0.2, label="random parts: p5 - median")
        if min_efficiency > 0:
            ax.axhline(min_efficiency, color="C3", lw=1, ls="--", label="min_efficiency")
        unit = cases[0]["unit"]
        ax.set_xlabel(f"{kind} ({unit})")
        ax.set_ylabel("efficiency")
        ax.set_ylim(0.0, min(1.02, max(1e-3, 1.1 * max(float(y.max()), nominal))))
        ax.grid(alpha=0.3)
    for ax in axes[len(kinds):]:
        ax.set_visible(False)
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle(f"efficiency against each tolerance ({doc['photons']} paired photons per part)")
    _save(fig, path)

"""The optimiser on designs it has never seen: a generated zoo against the baselines a user has.

    python benchmarks/design_zoo.py --seed 2                  # 24 designs, every method
    python benchmarks/design_zoo.py --seed 2 --methods ours   # only the default optimiser
    python benchmarks/design_zoo.py --seed 2 --shape          # + pipeline shape / verify of ours
                                                              #   and of the baselines near it

From one seed it draws designs in six families (`FAMILIES`: parallel beam
with a window sensor where a paraboloid fits -- the antenna-like boxes --,
parallel with a wall sensor, isotropic and Lambertian with either), boxes
from cube-like to 6:1 flat, sensors of 3-12 mm on every face at varied
positions, reflectivities 0.9-1.0.  Each design holds only the contract
sections ([box], [sensor], [source], [optics]): every method runs with its
defaults at the same budget of fitness evaluations (5,000), and every
result is then traced on the same fresh photons (`FINAL_PHOTONS`, one seed
for all), so the comparison is paired.

Methods (`METHODS`):
- ours: `pipeline optimize` defaults (the portfolio);
- paper_ga: `--optimizer ga --set ga.screen=1`, the paper's GA exactly (its operators,
  FFT chromosome, every individual on all its photons);
- sphere: the best of the paper's centred spherical sections;
- plane: the best flat plane (and the planes with the sensor skirts);
- random: random search on a generic chromosome;
- cma: pycma's CMA-ES on a generic chromosome;
- ngopt, pso: nevergrad's NGOpt and PSO on a generic chromosome.
The generic chromosome is what a user would reach for: Legendre polynomials
of degree < 4 per axis (16 genes), each decoded surface clipped into the
same buildable height range as ours (`FabricationLimits.project`: floor,
top, sensor skirts), fitness the efficiency on `photons` photons (common
within a generation, fresh each).

The generic surfaces are not held to the slope and curvature limits ours
searches within, so a baseline's surface can be one that the geometry stage refuses
or has to smooth.  What a user gets is the part: with --shape every
baseline whose surface comes within `PART_MARGIN` of ours goes through
`pipeline shape` and `pipeline verify` like ours, and the summary compares
part with part (a refused surface has no part: 0).  `violation` in each
method's record is `FabricationLimits.violation` of its surface (0: within
the limits).  Each part's record also holds `face`: its optical face read
back from the STL on the optimiser's grid and measured against the same
limits (`pipeline.verify.face`), since `pipeline shape` smooths a surface
from elsewhere only to its departure bounds; a last table compares the
parts with every part held to those limits (`summarize_within_limits`).

Results go to exports/zoo/SEED/NAME.json (a finished design is not re-run
unless --force), the table to exports/zoo/SEED/summary.md.  `--run-seed R`
runs every method again with its own seed R instead of 1 (ours' `--seed`,
the baselines' random streams and search photons) on the same designs and
the same final photons, into exports/zoo/SEED-runR: how far a method's
result moves with its seed alone; `--summary --run-seeds 1,2,3` then
tabulates each method's mean over those seeds (`summarize_run_seeds`).  Needs nevergrad
for ngopt / pso (`pip install -e '.[zoo]'`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# pipeline before numpy: ours runs in this process, and its BLAS kernel pin
# holds only for a BLAS not yet loaded (pipeline/blas_threads.py)
import pipeline  # noqa: E402,F401
import numpy as np  # noqa: E402

from pipeline.design import design_from_dict  # noqa: E402
from pipeline.ga.settings import grid_axes, grid_nodes  # noqa: E402

FAMILIES = ("parallel-window", "parallel-wall", "isotropic-window", "isotropic-wall",
            "lambertian-window", "lambertian-wall")
METHODS = ("ours", "paper_ga", "sphere", "plane", "random", "cma", "ngopt", "pso")
BUDGET = 5000
PHOTONS = 2000
FINAL_PHOTONS = 100_000
FINAL_SEED = 90210
#: Search photon seeds of one run seed to the next (--run-seed): apart by more than any
#: run's fitness calls, so no two runs share photons.
SEARCH_SEED_STRIDE = 100_000
GENERIC_MODES = 4
#: With --shape, a baseline whose surface efficiency is at least this fraction of ours
#: is shaped and verified too; further below, its surface's efficiency stands in for
#: its part (ours' parts came within -0.9 % to +2.4 % of their surfaces, docs/geometry.md).
PART_MARGIN = 0.97


# ---- the zoo ------------------------------------------------------------------------

def draw_design(family: str, k: int, rng: np.random.Generator, perfect: bool = False) -> dict:
    """One design table (TOML-shaped dict) of `family` (`perfect`: every reflectivity 1, the paper's)."""
    source, where = family.split("-")
    W = float(rng.uniform(40.0, 150.0))
    D = float(W * rng.uniform(0.5, 1.0))
    s = float(rng.uniform(3.0, 12.0))
    if where == "window":
        cx = float(rng.uniform(s, W - s))
        cy = float(rng.uniform(s, D - s))
        reach = max(math.hypot(cx - a, cy - b) for a in (0, W) for b in (0, D))
        if source == "parallel":
            # antenna-like: tall enough for a focusing paraboloid (f between reach/2 and H)
            H = float(reach * rng.uniform(0.6, 1.0))
        else:
            H = float(max(W, D) / rng.uniform(1.0, 6.0))
        sensor = {"face": "window", "center": [cx, cy], "size": [s, s]}
    else:
        H = float(max(W, D) / rng.uniform(1.0, 6.0))
        s = min(s, 0.6 * H)
        face = str(rng.choice(["x0", "x1", "y0", "y1"]))
        along = D if face in ("x0", "x1") else W
        cu = float(rng.uniform(s / 2, along - s / 2))
        cv = float(rng.uniform(s / 2, H - s / 2))
        sensor = {"face": face, "center": [cu, cv], "size": [s, s]}
    refl = {key: float(rng.uniform(0.9, 1.0)) for key in ("reflector", "walls", "window")}
    if perfect:
        refl = {key: 1.0 for key in refl}
    return {"name": f"zoo-{family}-{k}", "box": {"width": W, "depth": D, "height": H},
            "sensor": sensor, "source": {"kind": source},
            "optics": {"max_reflections": 50, "reflectivity": refl}}


def generate_zoo(seed: int, per_family: int = 4, perfect: bool = False) -> list[tuple[str, dict]]:
    """(family, design table) for `per_family` designs of every family, from one seed.

    `perfect` draws the same boxes and sensors with every reflectivity 1.
    """
    rng = np.random.default_rng(seed)
    return [(fam, draw_design(fam, k, rng, perfect)) for fam in FAMILIES for k in range(per_family)]


# ---- the problem every baseline sees -------------------------------------------------

def on_ours_grid(design):
    """`design` with ours' grid written out (`grid_nodes`: 128 nodes along the window of a
    parallel beam on a wall sensor), so that every method, the paper's GA too, searches and
    is traced on one grid."""
    nx, ny = grid_nodes(design)
    return design.replace(surface=dataclasses.replace(design.surface, nx=nx, ny=ny))


class Generic:
    """A user's generic set-up: Legendre genes -> buildable heights -> efficiency."""

    def __init__(self, design):
        from pipeline.ga.chromosome import LegendreChromosome
        from pipeline.ga.fabrication import FabricationLimits
        from pipeline.trace.scene import Scene

        self.design = design
        self.x, self.y = grid_axes(design)
        self.chrom = LegendreChromosome(self.x.size, self.y.size, GENERIC_MODES)
        self.limits = FabricationLimits.from_design(design, self.x, self.y)
        self.scene = Scene.from_design(design)
        self.H = design.box.height
        # the run's seed (--run-seed, in the design's ga.seed as ours takes it): the
        # baselines' own streams and their search photons; seed 1 is the zoo's first run
        self.seed = design.ga.seed
        self.evaluations = 0
        self.calls = 0

    def heights(self, genes) -> np.ndarray:
        return self.limits.project(self.chrom.decode(np.atleast_2d(genes)))

    def fitness_of_heights(self, zs) -> np.ndarray:
        from pipeline.trace.kernel import trace_population

        self.calls += 1
        self.evaluations += len(zs)
        photon_seed = 1000 + self.calls + SEARCH_SEED_STRIDE * (self.seed - 1)
        return trace_population(self.scene, self.x, self.y, zs, PHOTONS, photon_seed).efficiency

    def fitness(self, genes) -> np.ndarray:
        return self.fitness_of_heights(self.heights(genes))

    def start(self) -> np.ndarray:
        x0 = np.zeros(self.chrom.size)
        x0[0] = 0.5 * self.H
        return x0


# ---- methods: each returns (heights (ny, nx), evaluations) -----------------------------

def run_ours(design, out: Path):
    from pipeline.ga.run import optimize

    res = optimize(design, out / "ours")
    return res.surface.z, res.evaluations


def run_paper_ga(design, out: Path):
    from pipeline.ga.run import optimize

    # the paper's GA exactly: every individual on all its photons (the GA's own
    # default screens them, docs/optimizer.md "Screened generations")
    d = design.replace(ga=dataclasses.replace(design.ga, optimizer="ga", screen=1.0))
    res = optimize(d, out / "paper_ga")
    return res.surface.z, res.evaluations


def run_sphere(design, out: Path):
    from pipeline.ga.population import sphere_radii, sphere_sections

    g = Generic(design)
    radii = sphere_radii(design, 200)
    zs = g.limits.project(sphere_sections(design, g.x, g.y, radii, g.limits.floor))
    f = g.fitness_of_heights(zs)
    return zs[int(np.argmax(f))], g.evaluations


def run_plane(design, out: Path):
    g = Generic(design)
    H = g.H
    flat = np.linspace(float(g.limits.lower.max()), H, 100)        # plain planes, sensor uncovered
    low = np.linspace(g.limits.floor, H, 100)                       # planes with the skirts
    zs = np.concatenate([np.broadcast_to(flat[:, None, None], (100, g.y.size, g.x.size)),
                         g.limits.project(np.broadcast_to(low[:, None, None], (100, g.y.size, g.x.size)))])
    f = g.fitness_of_heights(zs)
    return zs[int(np.argmax(f))], g.evaluations


def _random_genes(g: Generic, n: int, rng) -> np.ndarray:
    genes = rng.uniform(-0.5, 0.5, (n, g.chrom.size)) * g.H
    genes[:, 0] = rng.uniform(0.0, 1.0, n) * g.H
    return genes


def run_random(design, out: Path):
    g = Generic(design)
    rng = np.random.default_rng(6 + g.seed)
    best, best_f = None, -1.0
    while g.evaluations < BUDGET:
        genes = _random_genes(g, 100, rng)
        f = g.fitness(genes)
        i = int(np.argmax(f))
        if f[i] > best_f:
            best, best_f = genes[i], f[i]
    return g.heights(best)[0], g.evaluations


def run_cma(design, out: Path):
    import cma

    g = Generic(design)
    es = cma.CMAEvolutionStrategy(g.start(), 0.25 * g.H, {"seed": 6 + g.seed, "verbose": -9})
    while g.evaluations < BUDGET and not es.stop():
        X = np.array(es.ask())
        es.tell(list(X), list(-g.fitness(X)))
    return g.heights(es.result.xfavorite)[0], g.evaluations


def _nevergrad(design, name: str):
    import nevergrad as ng

    g = Generic(design)
    param = ng.p.Array(init=g.start(), lower=-g.H, upper=g.H)
    param.random_state = np.random.RandomState(6 + g.seed)
    workers = 20
    opt = ng.optimizers.registry[name](parametrization=param, budget=BUDGET, num_workers=workers)
    while g.evaluations < BUDGET:
        cands = [opt.ask() for _ in range(min(workers, BUDGET - g.evaluations))]
        f = g.fitness(np.array([c.value for c in cands]))
        for c, v in zip(cands, f):
            opt.tell(c, -float(v))
    rec = opt.provide_recommendation()
    return g.heights(rec.value)[0], g.evaluations


def run_ngopt(design, out: Path):
    return _nevergrad(design, "NGOpt")


def run_pso(design, out: Path):
    return _nevergrad(design, "PSO")


RUNNERS = {"ours": run_ours, "paper_ga": run_paper_ga, "sphere": run_sphere, "plane": run_plane,
           "random": run_random, "cma": run_cma, "ngopt": run_ngopt, "pso": run_pso}


# ---- one design ------------------------------------------------------------------------

def final_efficiencies(design, zs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Efficiency and binomial error of each heightfield on the same fresh photons."""
    from pipeline.trace.kernel import trace_population
    from pipeline.trace.scene import Scene

    x, y = grid_axes(design)
    res = trace_population(Scene.from_design(design), x, y, zs, FINAL_PHOTONS, FINAL_SEED)
    return res.efficiency, res.stderr


def paraboloid_bound(design) -> float | None:
    """Antenna-like designs: the best focused paraboloid on the final photons (what is reachable)."""
    if design.sensor.face != "window" or design.source.kind != "parallel":
        return None
    from pipeline.ga.families import paraboloid_family
    from pipeline.ga.fabrication import FabricationLimits

    x, y = grid_axes(design)
    fam = paraboloid_family(design, x, y, n_vertex=1, n_focal=40)
    focused = [k for k, n in enumerate(fam.names) if n.startswith("focused")]
    if not focused:
        return None
    zs = FabricationLimits.from_design(design, x, y).project(fam.z[focused])
    return float(final_efficiencies(design, zs)[0].max())


def violations(design, zs: np.ndarray) -> np.ndarray:
    """`FabricationLimits.violation` of each heightfield on the optimiser's grid (0: buildable)."""
    from pipeline.ga.fabrication import FabricationLimits

    x = np.linspace(0, design.box.width, zs.shape[2])
    y = np.linspace(0, design.box.depth, zs.shape[1])
    return FabricationLimits.from_design(design, x, y).violation(zs)


def part_value(info: dict | None) -> float | None:
    """The efficiency of a shaped and verified part; 0 when shape or verify refused it."""
    if not info:
        return None
    if info.get("shape_exit") != 0 or info.get("verify_exit") != 0:
        return 0.0
    return info.get("part_efficiency")


def shape_and_verify(design, table: dict, out: Path, method: str = "ours") -> dict:
    """`pipeline shape` and `pipeline verify` of `method`'s surface, as a user runs them.

    Ours is the optimiser's own surface.npz; a baseline's is its saved
    heights on the optimiser's grid, written to ``out/METHOD/surface.npz``.
    """
    import subprocess

    toml = out / "design.toml"
    toml.write_text(_toml(table), encoding="utf-8")
    part_dir = out / method
    if method != "ours":
        from pipeline.surface_io import Heightfield, save_surface

        z = np.load(out / f"{method}.npy")
        part_dir.mkdir(parents=True, exist_ok=True)
        save_surface(part_dir / "surface.npz", Heightfield(np.linspace(0, design.box.width, z.shape[1]),
                                                            np.linspace(0, design.box.depth, z.shape[0]), z))
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin:/usr/local/bin"}
    import os
    env = os.environ | env
    t0 = time.perf_counter()
    shape = subprocess.run([sys.executable, "-m", "pipeline", "shape", str(toml), "--surface",
                            str(part_dir / "surface.npz"), "--out", str(part_dir)],
                           capture_output=True, text=True, env=env)
    t1 = time.perf_counter()
    verify = subprocess.run([sys.executable, "-m", "pipeline", "verify", str(toml), "--mesh",
                             str(part_dir / "reflector.stl"), "--photons", "200000", "--json"],
                            capture_output=True, text=True, env=env) if shape.returncode == 0 else None
    t2 = time.perf_counter()
    info = {"shape_exit": shape.returncode, "verify_exit": verify.returncode if verify else None,
            "shape_s": t1 - t0, "verify_s": t2 - t1}
    if shape.returncode:
        info["shape_error"] = (shape.stderr or shape.stdout).strip().splitlines()[-1:]
    geo = part_dir / "geometry.json"
    if geo.is_file():
        g = json.loads(geo.read_text())
        info["smoothing_departure_max_mm"] = g["smoothing"]["departure_max_mm"]
        info["smoothing_exact"] = g["smoothing"].get("exact")
        eff = g.get("efficiency", {})
        if "smoothed" in eff:
            info["smoothed_efficiency"] = eff["smoothed"]["efficiency"]
            info["optimised_efficiency"] = eff["optimised"]["efficiency"]
    if verify is not None and verify.stdout.strip().startswith("{"):
        v = json.loads(verify.stdout)
        info["part_efficiency"] = v.get("efficiency")
        info["verify_failures"] = v.get("failures")
    if shape.returncode == 0:
        info["face"] = part_face(design, part_dir / "reflector.stl")
    return info


def part_face(design, stl: Path) -> dict:
    """The part's optical face against the fabrication limits ours is held to (`pipeline.verify.face`)."""
    from pipeline.trace.mesh_io import load_reflector_mesh
    from pipeline.verify.face import face_limits, optical_face

    face = optical_face(load_reflector_mesh(stl), design.box.width, design.box.depth,
                        *grid_nodes(design))
    return face_limits(design, face)


def values_within_limits(doc: dict) -> tuple[float, dict[str, float]] | None:
    """(ours' part, each baseline's value), every part held to the limits ours is held to.

    A part whose face breaks them counts 0 (`within_limits`); a baseline not
    shaped counts by its surface (`summarize_within_limits` says why).  None
    when ours' part or its face was not measured, or no baseline ran.
    """
    ours = within_limits(doc.get("part"))
    if ours is None or "face" not in doc["part"]:
        return None
    shaped = doc.get("baseline_parts", {})
    value = {m: within_limits(shaped[m]) if m in shaped else v["efficiency"]
             for m, v in doc["methods"].items() if m != "ours" and "efficiency" in v}
    return (ours, value) if value else None


def within_limits(info: dict | None) -> float | None:
    """`part_value`, and 0 for a part whose face breaks the slope or curvature limits."""
    value = part_value(info)
    if value and info.get("face", {}).get("violation", 0.0) > 0:
        return 0.0
    return value


def _toml(table: dict) -> str:
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(a) for a in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(a)}" for k, a in v.items()) + " }"
        return repr(v)
    lines = [f'name = {val(table["name"])}']
    for section in ("box", "sensor", "source", "optics"):
        lines.append(f"[{section}]")
        lines += [f"{k} = {val(v)}" for k, v in table[section].items()]
    return "\n".join(lines) + "\n"


def run_design(family: str, table: dict, methods, root: Path, force: bool, shape: bool,
               run_seed: int = 1) -> dict:
    out = root / table["name"]
    path = root / f"{table['name']}.json"
    done = json.loads(path.read_text()) if path.is_file() else {}
    if done.get("table") != table:
        done = {}
    design = on_ours_grid(design_from_dict(table, table["name"]))
    design = design.replace(ga=dataclasses.replace(design.ga, seed=run_seed))
    out.mkdir(parents=True, exist_ok=True)
    # --force re-runs the methods asked for; the others' results stay
    rerun = set(methods) if force else set()
    results = {m: v for m, v in done.get("methods", {}).items() if m not in rerun}
    if "ours" in rerun:
        done.pop("part", None)
    done["baseline_parts"] = {m: v for m, v in done.get("baseline_parts", {}).items() if m not in rerun}
    for m in methods:
        if m in results:
            continue
        t0 = time.perf_counter()
        z, evaluations = RUNNERS[m](design, out)
        seconds = time.perf_counter() - t0
        np.save(out / f"{m}.npy", z)
        results[m] = {"evaluations": int(evaluations), "seconds": seconds}
        print(f"  {table['name']} {m}: {seconds:.1f} s", file=sys.stderr, flush=True)
    names = sorted(results)
    zs = np.stack([np.load(out / f"{m}.npy") for m in names])
    eff, err = final_efficiencies(design, zs)
    viol = violations(design, zs)
    for m, e, s, v in zip(names, eff, err, viol):
        results[m] |= {"efficiency": float(e), "stderr": float(s), "violation": float(v)}
    doc = {"family": family, "table": table, "methods": results,
           "paraboloid_bound": done.get("paraboloid_bound", paraboloid_bound(design))}
    if shape and "ours" in results:
        doc["part"] = done.get("part") or shape_and_verify(design, table, out)
        parts = dict(done.get("baseline_parts", {}))
        for m in names:
            if (m != "ours" and m not in parts
                    and results[m]["efficiency"] >= PART_MARGIN * results["ours"]["efficiency"]):
                parts[m] = shape_and_verify(design, table, out, m)
                print(f"  {table['name']} {m}: part {parts[m].get('part_efficiency')}"
                      f" (shape {parts[m]['shape_exit']}, verify {parts[m]['verify_exit']})",
                      file=sys.stderr, flush=True)
        # parts shaped before the face was measured: measure it on the STL they left
        for m, info in [("ours", doc["part"]), *parts.items()]:
            stl = out / m / "reflector.stl"
            if info.get("shape_exit") == 0 and "face" not in info and stl.is_file():
                info["face"] = part_face(design, stl)
        doc["baseline_parts"] = parts
    else:
        for key in ("part", "baseline_parts"):
            if done.get(key):
                doc[key] = done[key]
    path.write_text(json.dumps(doc, indent=1))
    return doc


def summarize(docs: list[dict]) -> str:
    """Markdown: every design, then per family the median and worst ratio of ours to the best baseline."""
    methods = [m for m in METHODS if any(m in d["methods"] for d in docs)]
    lines = ["| design | " + " | ".join(methods) + " | ours / best baseline | ours s"
             " | part (mesh engine) | smoothing max mm | shape, verify exit | paraboloid bound |",
             "|---|" + "---|" * (len(methods) + 6)]
    ratios: dict[str, list[float]] = {}
    for d in docs:
        r = d["methods"]
        r = {m: v for m, v in r.items() if "efficiency" in v}       # traced on the final photons
        row = [f"{r[m]['efficiency']:.4f}" if m in r else "-" for m in methods]
        base = [r[m]["efficiency"] for m in methods if m != "ours" and m in r]
        ratio = r["ours"]["efficiency"] / max(base) if base and "ours" in r and max(base) > 0 else float("nan")
        ratios.setdefault(d["family"], []).append(ratio)
        secs = f"{r['ours']['seconds']:.0f}" if "ours" in r else "-"
        part = d.get("part", {})
        eff = part.get("part_efficiency")
        smooth = part.get("smoothing_departure_max_mm")
        made = (f"{eff:.4f}" if eff is not None else "-",
                f"{smooth:.3f}" if smooth is not None else "-",
                f"{part['shape_exit']}, {part['verify_exit']}" if part else "-",
                f"{d['paraboloid_bound']:.4f}" if d.get("paraboloid_bound") is not None else "-")
        lines.append(f"| {d['table']['name']} | " + " | ".join(row) + f" | {ratio:.3f} | {secs} | "
                     + " | ".join(made) + " |")
    lines += ["", "| family | designs | median ours / best baseline | worst |", "|---|---|---|---|"]
    for fam in FAMILIES:
        v = np.array(ratios.get(fam, []))
        if v.size:
            lines.append(f"| {fam} | {v.size} | {np.nanmedian(v):.3f} | {np.nanmin(v):.3f} |")
    if any(d.get("part") for d in docs):
        lines += ["", *summarize_parts(docs)]
    return "\n".join(lines) + "\n"


def summarize_run_seeds(runs: dict[int, list[dict]]) -> str:
    """Markdown: each method's surface efficiency over several run seeds (`--run-seed`), per design.

    `runs` maps a run seed to its docs (the same designs, the same final
    photons).  Per design: each method's mean over the seeds, with its
    lowest and highest; ours' mean against the best baseline's mean; then per
    family the median and worst of that ratio, and of the single-seed ratios
    it averages (how far one seed's comparison can stray).
    """
    seeds = sorted(runs)
    by_name = [{d["table"]["name"]: d for d in runs[r]} for r in seeds]
    names = [n for n in by_name[0] if all(n in b for b in by_name)]
    methods = [m for m in METHODS
               if all(m in b[n]["methods"] and "efficiency" in b[n]["methods"][m] for b in by_name for n in names)]
    lines = [f"run seeds {', '.join(map(str, seeds))}: mean (lowest-highest) of each method's surface on the final photons",
             "", "| design | " + " | ".join(methods) + " | ours / best baseline, means | single seeds |",
             "|---|" + "---|" * (len(methods) + 2)]
    family: dict[str, list[float]] = {}
    single: dict[str, list[float]] = {}
    for n in names:
        eff = {m: np.array([b[n]["methods"][m]["efficiency"] for b in by_name]) for m in methods}
        best, ratio, per_seed = _against_best(eff["ours"], {m: eff[m] for m in methods if m != "ours"})
        fam = by_name[0][n]["family"]
        family.setdefault(fam, []).append(ratio)
        single.setdefault(fam, []).extend(per_seed)
        cells = [f"{eff[m].mean():.4f} ({eff[m].min():.4f}-{eff[m].max():.4f})" for m in methods]
        lines.append(f"| {n} | " + " | ".join(cells) + f" | {ratio:.3f} ({best}) | "
                     + ", ".join(f"{v:.3f}" for v in per_seed) + " |")
    lines += _family_lines(family, single)
    lines += _run_seeds_within_limits(seeds, by_name, names)
    return "\n".join(lines) + "\n"


def _against_best(ours: np.ndarray, base: dict[str, np.ndarray]) -> tuple[str, float, list[float]]:
    """(the baseline of best mean, ours' mean over its, ours over the best baseline on each seed).

    `ours` and each baseline hold one value per run seed."""
    def ratio(a: float, b: float) -> float:
        return a / b if b > 0 else (float("inf") if a > 0 else float("nan"))

    best = max(base, key=lambda m: base[m].mean())
    per_seed = [ratio(float(ours[k]), max(float(v[k]) for v in base.values())) for k in range(len(ours))]
    return best, ratio(float(ours.mean()), float(base[best].mean())), per_seed


def _family_lines(family: dict[str, list[float]], single: dict[str, list[float]]) -> list[str]:
    lines = ["", "| family | designs | median, means | worst, means | median, single seeds | worst, single seeds |",
             "|---|---|---|---|---|---|"]
    for fam in FAMILIES:
        if fam in family:
            v, w = np.array(family[fam]), np.array(single[fam])
            lines.append(f"| {fam} | {v.size} | {np.nanmedian(v):.3f} | {np.nanmin(v):.3f} | "
                         f"{np.nanmedian(w):.3f} | {np.nanmin(w):.3f} |")
    return lines


def _run_seeds_within_limits(seeds, by_name, names) -> list[str]:
    """The parts held to the limits (`values_within_limits`), each method's mean over the seeds,
    for the designs shaped on every seed (--shape); no lines when there are none."""
    lines = ["", f"parts held to the limits ours is held to, run seeds {', '.join(map(str, seeds))}: "
             "mean (lowest-highest); a baseline not shaped counts by its surface", "",
             "| design | ours part | best baseline within the limits, by its mean | ratio of means | single seeds |",
             "|---|---|---|---|---|"]
    family: dict[str, list[float]] = {}
    single: dict[str, list[float]] = {}
    for n in names:
        values = [values_within_limits(b[n]) for b in by_name]
        if any(v is None for v in values):
            continue
        methods = set.intersection(*(set(v[1]) for v in values))
        if not methods:
            continue
        ours = np.array([v[0] for v in values])
        base = {m: np.array([v[1][m] for v in values]) for m in sorted(methods)}
        best, ratio, per_seed = _against_best(ours, base)
        fam = by_name[0][n]["family"]
        family.setdefault(fam, []).append(ratio)
        single.setdefault(fam, []).extend(per_seed)
        lines.append(f"| {n} | {ours.mean():.4f} ({ours.min():.4f}-{ours.max():.4f}) | "
                     f"{base[best].mean():.4f} ({best}: {base[best].min():.4f}-{base[best].max():.4f}) | "
                     f"{ratio:.3f} | " + ", ".join(f"{v:.3f}" for v in per_seed) + " |")
    return lines + _family_lines(family, single) if family else []


def summarize_parts(docs: list[dict]) -> list[str]:
    """Markdown lines: ours' part against the best baseline's part, per design and per family.

    A baseline shaped and verified counts by its part (0 when refused); one
    not shaped (its surface below `PART_MARGIN` of ours) by its surface.
    """
    lines = ["| design | ours part | best baseline part | ours part / best baseline part"
             " | baselines shaped: part (surface, violation) |", "|---|---|---|---|---|"]
    ratios: dict[str, list[float]] = {}
    for d in docs:
        ours = part_value(d.get("part"))
        if ours is None:
            continue
        r = {m: v for m, v in d["methods"].items() if "efficiency" in v and m != "ours"}
        shaped = d.get("baseline_parts", {})
        value = {m: (part_value(shaped[m]) if m in shaped else v["efficiency"]) for m, v in r.items()}
        if not value:
            continue        # no baseline run on this design (yet): nothing to compare with
        best = max(value, key=value.get)
        ratio = ours / value[best] if value[best] > 0 else float("inf")
        ratios.setdefault(d["family"], []).append(ratio)
        notes = ", ".join(f"{m} {'refused' if part_value(shaped[m]) == 0 else f'{part_value(shaped[m]):.4f}'}"
                          f" ({r[m]['efficiency']:.4f}, {r[m].get('violation', float('nan')):.2g})"
                          for m in sorted(shaped)) or "-"
        lines.append(f"| {d['table']['name']} | {ours:.4f} | {value[best]:.4f} ({best}) | {ratio:.3f} | {notes} |")
    lines += ["", "| family | designs | median ours part / best baseline part | worst |", "|---|---|---|---|"]
    for fam in FAMILIES:
        v = np.array(ratios.get(fam, []))
        if v.size:
            lines.append(f"| {fam} | {v.size} | {np.median(v):.3f} | {np.min(v):.3f} |")
    within = summarize_within_limits(docs)
    return lines + (["", *within] if within else [])


def summarize_within_limits(docs: list[dict]) -> list[str]:
    """Markdown lines: the same comparison with every part held to the limits ours is held to.

    The geometry stage smooths a surface from elsewhere only to its departure
    bounds, so a baseline's part can be steeper than `max_slope` or tighter
    than `min_radius`, measured on its face (`part_face`): such a part counts
    0 here, as ours would.  A baseline not shaped counts by its surface, as
    in `summarize_parts`, whatever its violation: its surface is below ours
    by `PART_MARGIN`, so that can only understate ours' lead.
    """
    if not any("face" in (d.get("part") or {}) for d in docs):
        return []
    lines = ["| design | ours part (slope deg, radius mm) | best baseline part within the limits"
             " | ratio | baseline parts outside the limits: part (slope deg, radius mm) |",
             "|---|---|---|---|---|"]
    ratios: dict[str, list[float]] = {}
    for d in docs:
        values = values_within_limits(d)
        if values is None:
            continue
        ours, value = values
        shaped = d.get("baseline_parts", {})
        best = max(value, key=value.get)
        ratio = ours / value[best] if value[best] > 0 else float("inf")
        ratios.setdefault(d["family"], []).append(ratio)

        def face(info):
            f = info["face"]
            radius = "-" if f["min_radius_mm"] is None else f"{f['min_radius_mm']:.2g}"
            return f"{f['max_slope_deg']:.0f}, {radius}"
        outside = ", ".join(f"{m} {part_value(i):.4f} ({face(i)})" for m, i in sorted(shaped.items())
                            if part_value(i) and "face" in i and i["face"]["violation"] > 0) or "-"
        lines.append(f"| {d['table']['name']} | {part_value(d['part']):.4f} ({face(d['part'])})"
                     f"{'' if ours else ' outside'} | {value[best]:.4f} ({best}) | {ratio:.3f} | {outside} |")
    lines += ["", "| family | designs | median ours part / best baseline part, within the limits | worst |",
              "|---|---|---|---|"]
    for fam in FAMILIES:
        v = np.array(ratios.get(fam, []))
        if v.size:
            lines.append(f"| {fam} | {v.size} | {np.median(v):.3f} | {np.min(v):.3f} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=2, help="the zoo's seed")
    ap.add_argument("--run-seed", type=int, default=1,
                    help="every method's own seed (ours' --seed, the baselines' streams and search "
                         "photons); the final photons stay the same. Results of a seed other than 1 "
                         "go to OUT/SEED-runR")
    ap.add_argument("--run-seeds", default="",
                    help="with --summary: comma-separated run seeds already run, tabulated together "
                         "(each method's mean over them, per design)")
    ap.add_argument("--per-family", type=int, default=4)
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated, of " + ", ".join(METHODS))
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--designs", default="", help="comma-separated indices into the zoo (default all)")
    ap.add_argument("--out", default=str(ROOT / "exports" / "zoo"))
    ap.add_argument("--force", action="store_true", help="re-run methods already done")
    ap.add_argument("--shape", action="store_true", help="shape and verify ours (pipeline shape / verify)")
    ap.add_argument("--perfect", action="store_true",
                    help="the same zoo with every reflectivity 1 (the paper's mirrors)")
    ap.add_argument("--summary", action="store_true",
                    help="only tabulate the designs already run (no tracing)")
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    bad = [m for m in methods if m not in RUNNERS]
    if bad:
        ap.error(f"unknown method(s) {bad}")
    families = set(args.families.split(","))
    if args.run_seed < 1:
        ap.error(f"--run-seed: must be >= 1, got {args.run_seed}")
    zoo = generate_zoo(args.seed, args.per_family, args.perfect)
    pick = [int(i) for i in args.designs.split(",") if i] or range(len(zoo))
    if args.run_seeds:
        if not args.summary:
            ap.error("--run-seeds tabulates runs already made: use it with --summary")
        seeds = [int(r) for r in args.run_seeds.split(",") if r]
        runs = {r: _saved_docs(_zoo_root(args, r), zoo, pick, families) for r in seeds}
        text = summarize_run_seeds(runs)
        (Path(args.out) / f"{_zoo_root(args, 1).name}-run-seeds.md").write_text(text)
        print(text)
        return 0
    root = _zoo_root(args, args.run_seed)
    root.mkdir(parents=True, exist_ok=True)
    docs = _saved_docs(root, zoo, pick, families) if args.summary else []
    to_run = [] if args.summary else [zoo[i] for i in pick if zoo[i][0] in families]
    for family, table in to_run:
        docs.append(run_design(family, table, methods, root, args.force, args.shape, args.run_seed))
        ours = docs[-1]["methods"].get("ours", {})
        print(f"{table['name']}: " + ", ".join(f"{m} {r['efficiency']:.4f}" for m, r in docs[-1]["methods"].items())
              + (f"  (ours {ours.get('seconds', 0):.0f} s)" if ours else ""), flush=True)
    text = summarize(docs)
    (root / "summary.md").write_text(text)
    print(text)
    return 0


def _zoo_root(args, run_seed: int) -> Path:
    """The folder of one zoo seed's results for one run seed (run seed 1: the zoo's first run)."""
    return Path(args.out) / ((f"{args.seed}-perfect" if args.perfect else str(args.seed))
                             + (f"-run{run_seed}" if run_seed != 1 else ""))


def _saved_docs(root: Path, zoo, pick, families) -> list[dict]:
    """The results already in `root` of the picked designs of `families`."""
    docs = []
    for i in pick:
        family, table = zoo[i]
        path = root / f"{table['name']}.json"
        if family in families and path.is_file():
            docs.append(json.loads(path.read_text()))
    return docs


if __name__ == "__main__":
    sys.exit(main())

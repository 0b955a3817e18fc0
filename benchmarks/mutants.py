"""Mutation testing: break the code on purpose, one plausible bug at a time, and run the tests.

    python benchmarks/mutants.py                 # the quick set: most of issue 11's mutants, one per area (~5 min)
    python benchmarks/mutants.py --all           # every mutant below (~25 min on 2 cores)
    python benchmarks/mutants.py --only kernel-  # the mutants whose name starts so
    python benchmarks/mutants.py --list          # what each mutant does
    python benchmarks/mutants.py --markdown      # the results as the table of docs/testing.md

The repository is copied once into a temporary folder (with the numba caches,
so unchanged kernels need not compile again); each mutant replaces one
snippet of one file in the copy, runs the tests that guard that code (pytest
``-x``: the first failure kills it) and, where CI's `pipeline check` is what
guards it, that too; then the file and its caches are put back.  A mutant is
killed when a test fails (or the code no longer imports); it survives when
everything passes.  A snippet that is no longer in its file is reported as
"stale" (the code changed: update the mutant), never silently dropped.

The kill rate and the survivors left on purpose are recorded in docs/testing.md.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PHYSICS = ["tests/test_optics_per_surface.py", "tests/test_engines_agree.py", "tests/test_kernel_physics.py"]
#: The same, the paired engine comparison first (the mutants issue 11 names for it).
PAIRED_FIRST = ["tests/test_engines_agree.py", "tests/test_optics_per_surface.py", "tests/test_kernel_physics.py"]
GA = ["tests/test_ga_operators.py", "tests/test_ga_noise.py", "tests/test_optimizer_photons.py",
      "tests/test_resume_everything.py",
      "tests/test_ga_run.py", "tests/test_ga_chromosome.py"]
GEOMETRY = ["tests/test_geometry.py", "tests/test_verify.py"]
VERIFY = ["tests/test_verify.py", "tests/test_verdict.py"]
CHECK = ["tests/test_run_check.py"]
#: The screened GA and the known counts it hands the tracer.
SCREEN = ["tests/test_ga_screen.py", "tests/test_trace_fates.py"]
MACHINE = ["tests/test_atomic.py", "tests/test_machine_errors.py", "tests/test_cli_main.py"]
#: CI's regression check of the optimiser alone (the short run against designs/NAME/optimizer.json).
CHECK_OPTIMIZER = ["check", "designs", "--skip", "trace", "--skip", "part"]


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    old: str            # must occur exactly once in `file`
    new: str
    tests: tuple
    why: str
    check: tuple = ()   # `pipeline ...` arguments run after the tests (what CI runs)


M = Mutant
MUTANTS = [
    # ---- physics written once (pipeline/trace/interaction.py): both engines at once -----
    M("physics-swap-reflector-walls-R", "pipeline/trace/interaction.py",
      "        r, f, absorbed = phys[PH_R_REFLECTOR], phys[PH_D_REFLECTOR], ABSORBED_REFLECTOR",
      "        r, f, absorbed = phys[PH_R_WALLS], phys[PH_D_REFLECTOR], ABSORBED_REFLECTOR",
      tuple(PHYSICS), "the reflector reflects with the walls' reflectivity (issue 11's kernel swap, now shared)"),
    M("physics-max-reflections-minus-5", "pipeline/trace/interaction.py",
      "    max_ref = int(phys[PH_MAXREF])", "    max_ref = int(phys[PH_MAXREF]) - 5", tuple(PHYSICS),
      "five reflections fewer than max_reflections (issue 11: 45 instead of 50)"),
    M("physics-limit-off-by-one", "pipeline/trace/interaction.py",
      "    nref += 1\n    if nref > max_ref:\n        return LOST_AT_CAP, dx, dy, dz, region, nref - 1, nsens\n"
      "    if r < 1.0",
      "    nref += 1\n    if nref >= max_ref:\n        return LOST_AT_CAP, dx, dy, dz, region, nref - 1, nsens\n"
      "    if r < 1.0", tuple(PHYSICS), "the reflection cap one reflection too early"),
    M("physics-sensor-10pc-smaller", "pipeline/trace/interaction.py",
      "        if (params[b + S_FACE] == s and params[b + S_U0] <= fu <= params[b + S_U1]\n"
      "                and params[b + S_V0] <= fv <= params[b + S_V1]):",
      "        du = 0.025 * (params[b + S_U1] - params[b + S_U0])\n"
      "        dv = 0.025 * (params[b + S_V1] - params[b + S_V0])\n"
      "        if (params[b + S_FACE] == s and params[b + S_U0] + du <= fu <= params[b + S_U1] - du\n"
      "                and params[b + S_V0] + dv <= fv <= params[b + S_V1] - dv):",
      tuple(PHYSICS), "every sensor 5 % narrower on each axis (about 10 % of its area)"),
    M("physics-sensor-efficiency-ignored", "pipeline/trace/interaction.py",
      "        if sensor_eff >= 1.0 or uniform(key, photon, draw) < sensor_eff:", "        if True:",
      tuple(PHYSICS), "every photon on a sensor detected"),
    M("physics-one-survival-draw", "pipeline/trace/interaction.py",
      "    if r < 1.0 and uniform(key, photon, DRAW_SURVIVAL + nref) >= r:",
      "    if r < 1.0 and uniform(key, photon, DRAW_SURVIVAL) >= r:", tuple(PHYSICS),
      "the same survival draw for every reflection of a photon"),
    M("physics-half-reflection", "pipeline/trace/interaction.py",
      "    dn = 2.0 * (dx * nx + dy * ny + dz * nz)", "    dn = 1.9 * (dx * nx + dy * ny + dz * nz)",
      tuple(PHYSICS), "reflection not specular (normal component 0.9 instead of -1)"),
    M("physics-wall-normal-wrong-axis", "pipeline/trace/interaction.py",
      "    if s == X0:\n        return 1.0, 0.0, 0.0", "    if s == X0:\n        return 0.0, 1.0, 0.0",
      tuple(PHYSICS), "the wall x = 0 reflects as if it were y = 0"),
    # ---- physics: the heightfield kernel's own geometry --------------------------------
    M("kernel-sensor-looked-up-off", "pipeline/trace/kernel.py",
      "                sensor, eff, refl = sensor_at(params, s, hx, hy, hz)",
      "                sensor, eff, refl = sensor_at(params, s, hx + 0.3, hy + 0.3, hz + 0.3)",
      tuple(PAIRED_FIRST), "the kernel looks for the sensor 0.3 mm beside the hit (a sensor about 10 % off)"),
    M("kernel-skip-block-search", "pipeline/trace/kernel.py",
      "                    if (max(za, zb) + T_SLACK >= bmin[bj, bi]",
      "                    if (max(za, zb) - 0.5 >= bmin[bj, bi]", tuple(PHYSICS),
      "the block search misses blocks the ray grazes by less than 0.5 mm"),
    # ---- physics: sources -----------------------------------------------------------
    M("source-isotropic-is-lambertian", "pipeline/trace/sources.py",
      "        cos_t = 1.0 - u\n", "        cos_t = np.sqrt(1.0 - u)\n", tuple(PHYSICS),
      "the isotropic source samples cos^2 uniformly (Lambertian)"),
    M("source-starts-on-the-window-sensor", "pipeline/trace/sources.py",
      "        if not _on_window_sensor(params, x, y):", "        if True:", tuple(PHYSICS),
      "photons may start on a window sensor"),
    # ---- physics: the mesh engine's own geometry ---------------------------------------
    M("mesh-sensor-looked-up-off", "pipeline/trace/mesh.py",
      "            sensor, eff, refl = sensor_at(params, s, px, py, pz)",
      "            sensor, eff, refl = sensor_at(params, s, px + 0.3, py + 0.3, pz + 0.3)",
      tuple(PAIRED_FIRST), "the mesh engine looks for the sensor 0.3 mm beside the hit: its 6 mm "
      "sensor about 10 % off (issue 11's smaller mesh sensor)"),
    M("mesh-reflections-start-at-5", "pipeline/trace/mesh.py",
      "            ist[q, I_NREF], n_seg, ist[q, I_NSENS])",
      "            ist[q, I_NREF] + (5 if n_seg == 1 else 0), n_seg, ist[q, I_NSENS])",
      tuple(PAIRED_FIRST), "the mesh engine counts five reflections too many: its cap 45 instead of 50 (issue 11)"),
    M("mesh-normal-not-facing-the-ray", "pipeline/trace/mesh.py",
      "            if nx_ * dx + ny_ * dy + nz_ * dz > 0.0:  # face the incoming ray\n"
      "                nx_, ny_, nz_ = -nx_, -ny_, -nz_",
      "            if False:\n                nx_, ny_, nz_ = -nx_, -ny_, -nz_", tuple(PAIRED_FIRST),
      "the mesh engine keeps a triangle's normal whatever side the photon comes from"),
    M("mesh-relaunch-off-by-ten", "pipeline/trace/mesh.py",
      "RELAUNCH_MM = 1e-4", "RELAUNCH_MM = 1e-3", tuple(PHYSICS),
      "relaunch 1 um off the surface instead of 0.1 um"),
    M("scene-walls-window-swapped", "pipeline/trace/scene.py",
      "            r_reflector=o.reflectivity.reflector, r_walls=o.reflectivity.walls,\n"
      "            r_window=o.reflectivity.window,",
      "            r_reflector=o.reflectivity.reflector, r_walls=o.reflectivity.window,\n"
      "            r_window=o.reflectivity.walls,",
      tuple(PHYSICS), "the design's walls and window reflectivity swapped on the way to the tracers"),
    M("scene-sensor-efficiency-and-reflectivity-swapped", "pipeline/trace/scene.py",
      "SceneSensor(s.face, s.rect, s.efficiency, s.reflectivity)",
      "SceneSensor(s.face, s.rect, s.reflectivity, s.efficiency)", tuple(PHYSICS),
      "a sensor's PDE read as its reflectivity and the other way round"),
    # ---- the optimiser ----------------------------------------------------------------
    M("ga-restore-fresh-rng", "pipeline/ga/algorithm.py",
      "        bitgen.state = meta[\"rng\"]\n", "        pass\n", ("tests/test_resume_everything.py", *GA),
      "resume restores a fresh operator RNG instead of the saved one (issue 11)", tuple(CHECK_OPTIMIZER)),
    M("ga-crossover-extrapolates", "pipeline/ga/crossover.py",
      "[m[alpha] - beta * (m[alpha] - d[alpha])]", "[m[alpha] + beta * (m[alpha] - d[alpha])]",
      tuple(GA), "the blend gene falls outside the parents", tuple(CHECK_OPTIMIZER)),
    M("ga-mutation-rate-inverted", "pipeline/ga/mutation.py",
      "    hit = rng.random(genes.shape) < rate", "    hit = rng.random(genes.shape) > rate",
      tuple(GA), "genes mutate with probability 1 - rate", tuple(CHECK_OPTIMIZER)),
    M("ga-truncation-keeps-the-worst", "pipeline/ga/selection.py",
      "    return order[:survivors_count(order.size, fraction)].copy()",
      "    return order[::-1][:survivors_count(order.size, fraction)].copy()",
      tuple(GA), "the worst survive", tuple(CHECK_OPTIMIZER)),
    M("ga-sign-test-reversed", "pipeline/ga/sign_test.py",
      "            return -1 if t > 0 else 1", "            return 1 if t > 0 else -1",
      tuple(GA), "the sign test ranks the loser first", tuple(CHECK_OPTIMIZER)),
    M("ga-same-photons-every-generation", "pipeline/ga/run.py",
      "    return _seed(seed, 1, generation)", "    return _seed(seed, 1, 1)",
      tuple(GA), "every generation evaluated on the same photons", tuple(CHECK_OPTIMIZER)),
    M("portfolio-same-common-photons", "pipeline/ga/portfolio.py",
      "        common = _seed(self.seed, 1, step)", "        common = _seed(self.seed, 1, 0)",
      ("tests/test_portfolio.py", *GA), "the portfolio compares every step on the same photons",
      tuple(CHECK_OPTIMIZER)),
    # ---- geometry ------------------------------------------------------------------------
    M("geometry-thin-shell", "pipeline/geometry/shell.py",
      "    r2 = thickness**2 - dx**2 - dy**2", "    r2 = (0.5 * thickness)**2 - dx**2 - dy**2",
      tuple(GEOMETRY), "the back offset by half the thickness"),
    M("geometry-holes-too-small", "pipeline/geometry/features.py",
      "    return 0.5 * diameter / np.cos(np.pi / segments)", "    return 0.45 * diameter / np.cos(np.pi / segments)",
      tuple(GEOMETRY), "mounting holes 10 % too narrow"),
    # ---- verification -------------------------------------------------------------------
    M("verify-min-wall-halved", "pipeline/verify/printability.py",
      "    return _check(thinnest, min_wall, thinnest >= min_wall,",
      "    return _check(thinnest, min_wall, thinnest >= 0.5 * min_wall,", tuple(VERIFY),
      "a wall half as thick as required passes"),
    M("verify-inside-box-loose", "pipeline/verify/printability.py",
      "    return _check(worst, tol, worst <= tol, \"mm\",", "    return _check(worst, tol, worst <= 100 * tol, \"mm\",",
      tuple(VERIFY), "a part 5 mm out of the box frame passes"),
    M("verify-window-coverage-ignored", "pipeline/verify/printability.py",
      "    good = ok & facing_down & (z > -tol) & (z <= height + tol)", "    good = ok | True",
      tuple(VERIFY), "a part with a hole through it covers the window"),
    M("verify-efficiency-check-backwards", "pipeline/verify/report_json.py",
      "\"pass\": bool(claimed - eff <= allowed),", "\"pass\": bool(eff - claimed <= allowed),",
      tuple(VERIFY), "a part short of its claim passes, one better than claimed fails"),
    M("verdict-not-run-counts-as-pass", "pipeline/verdict.py",
      "    if NOT_RUN in states:\n        return INCOMPLETE", "    if False:\n        return INCOMPLETE",
      tuple(VERIFY) + tuple(CHECK), "a check that could not run counts as passed (issue 11)"),
    # ---- pipeline check -------------------------------------------------------------------
    M("check-one-sided", "pipeline/regression.py",
      "    if abs(diff) > allowed:\n        way", "    if -diff > allowed:\n        way", tuple(CHECK),
      "the reference re-trace only fails on a loss, never on a rise (issue 11)"),
    M("check-tolerance-tripled", "pipeline/tolerances.py",
      "    sigmas: float = 4.0", "    sigmas: float = 12.0", tuple(CHECK) + tuple(PHYSICS),
      "three times the paired tolerance"),
    M("check-optimizer-history-ignored", "pipeline/regression_optimizer.py",
      "    for a, b in zip(ref[\"history\"], now[\"history\"]):", "    for a, b in []:", tuple(CHECK),
      "the optimiser regression compares only the final result"),
    # ---- machine errors and the CLI -----------------------------------------------------------
    M("atomic-leaves-temporaries", "pipeline/atomic.py",
      "        with contextlib.suppress(OSError):\n            tmp_path.unlink()\n        raise",
      "        raise", tuple(MACHINE), "a failed write leaves its temporary behind"),
    M("cli-drops-broken-commands", "pipeline/cli/main.py",
      "    if broken:\n        raise CommandLoadError(", "    if False:\n        raise CommandLoadError(",
      tuple(MACHINE), "a command whose module does not import is silently dropped (issue 11)"),
    M("cli-memory-error-traceback", "pipeline/cli/main.py",
      "    except MemoryError:\n", "    except ZeroDivisionError:\n", tuple(MACHINE),
      "out of memory ends in a traceback"),
    M("cli-disk-full-traceback", "pipeline/cli/main.py",
      "    except OSError as exc:\n        if not is_machine_error(exc):",
      "    except ZeroDivisionError as exc:\n        if not is_machine_error(exc):", tuple(MACHINE),
      "a full disk (or permission denied) ends in a traceback and exit 1 (issue 11)"),
    # ---- expected to survive: what no test here can see, left on purpose (docs/testing.md) ----
    M("kernel-slack-1e-6", "pipeline/trace/kernel.py", "T_SLACK = 1e-9", "T_SLACK = 1e-6", tuple(PHYSICS),
      "the kernel's grazing slack 1 nm instead of 1 pm"),
    M("physics-wall-top-slack-1mm", "pipeline/trace/interaction.py", "WALL_TOP_SLACK = 1e-6",
      "WALL_TOP_SLACK = 1.0", tuple(PHYSICS),
      "a wall hit up to 1 mm above the wall top counts as inside the box"),
    M("geometry-chord-margin", "pipeline/geometry/stage.py", "CHORD_MARGIN = 0.8", "CHORD_MARGIN = 0.95",
      tuple(GEOMETRY), "the face mesh refined to 95 % of its chord tolerance instead of 80 %"),
    M("resources-node-estimate-tenfold-low", "pipeline/resources.py", "KERNEL_BYTES_PER_NODE = 120",
      "KERNEL_BYTES_PER_NODE = 12", tuple(MACHINE), "the up-front memory estimate per grid node 10x too low"),
    # ---- issue 8, the part against its surface; the diffuse optimiser ----------------------
    M("geometry-plateau-rim-censored", "pipeline/geometry/smoothing.py",
      "            inside &= pad[dy:dy + ny, dx:dx + nx]\n    return inside\n",
      "            inside &= pad[dy:dy + ny, dx:dx + nx]\n    return m & _has_neighbour(m)\n", tuple(GEOMETRY),
      "the exact fit leaves a plateau's rim free (the spline dives below the floor there)"),
    M("geometry-rim-aimed-at-the-plane", "pipeline/geometry/smoothing.py", "RIM_DIP_MM = 0.05",
      "RIM_DIP_MM = 0.0", tuple(GEOMETRY), "the rim aimed at the clip plane (a tangent spline)"),
    M("geometry-traced-face-from-the-spline", "pipeline/geometry/stage.py",
      "        z = LinearTriInterpolator(tri, v[:, 2])(X, Y)",
      "        z = np.ma.masked_array(self.smoothing.surface.raw(X, Y))", tuple(GEOMETRY),
      "geometry.json's smoothed face sampled from the spline, not from the part's triangles"),
    M("geometry-nodes-snapped-onto-the-plane", "pipeline/geometry/stage.py",
      "plane + beyond * SNAP_MM, Z)", "plane, Z)", tuple(GEOMETRY),
      "meshed nodes near a clip plane put on it, not beyond it (an STL edge of four faces)"),
    M("portfolio-no-middle-run", "pipeline/ga/portfolio.py", "MIDDLE_SHARE = 0.5", "MIDDLE_SHARE = 0.0",
      ("tests/test_portfolio.py",), "no middle-chromosome refine run for diffuse light"),
    M("portfolio-best-plane-incumbent", "pipeline/ga/portfolio.py",
      "        if tops:\n            return max(tops, key=lambda i: self.cand_genes[i][0])",
      "        if False:\n            return max(tops, key=lambda i: self.cand_genes[i][0])",
      ("tests/test_portfolio.py",), "the final race's incumbent is the best-estimated plane again"),
    M("step-top-clip-on-the-plane", "pipeline/geometry/export_step.py",
      "        return wall_top + CLIP_GAP", "        return wall_top + 0.0", tuple(GEOMETRY),
      "the STEP's region above the wall top starts on the plane a top plateau's face touches"),
    M("zoo-refused-baseline-counts-its-surface", "benchmarks/design_zoo.py",
      "        return 0.0\n    return info.get(\"part_efficiency\")",
      "        return None\n    return info.get(\"part_efficiency\")", ("tests/test_zoo_parts.py",),
      "the zoo's part comparison counts a refused baseline by its surface"),
    M("face-limits-no-clip-snap", "pipeline/verify/face.py",
      "ON_PLANE_MM = 1e-3", "ON_PLANE_MM = 0.0", ("tests/test_part_fidelity.py",),
      "a float32 node a few micrometres off the floor counts the clip's crease as a tight curve"),
    M("zoo-within-limits-ignores-the-face", "benchmarks/design_zoo.py",
      '    if value and info.get("face", {}).get("violation", 0.0) > 0:',
      '    if value and info.get("face", {}).get("violation", 0.0) > 1e9:', ("tests/test_zoo_parts.py",),
      "the zoo's within-the-limits comparison counts a part steeper than max_slope"),
    M("geometry-face-limits-always-within", "pipeline/verify/face.py",
      '    record["within_limits"] = record["violation"] == 0.0',
      '    record["within_limits"] = True', ("tests/test_geometry.py",),
      "geometry.json says a 70-degree ridge is within the fabrication limits"),
    M("portfolio-no-radial-runs", "pipeline/ga/portfolio.py",
      "RADIAL_SHARE = 0.3\n", "RADIAL_SHARE = 0.0\n", ("tests/test_radial.py",),
      "no radial scan or runs for a parallel beam on a wall sensor"),
    M("radial-share-all-from-the-refine", "pipeline/ga/portfolio.py",
      "RADIAL_FROM_REFINE = 0.15\n", "RADIAL_FROM_REFINE = RADIAL_SHARE\n", ("tests/test_radial.py",),
      "the radial scan and runs take their whole share from the refine runs, leaving the radial refine little"),
    M("radial-scan-coarse", "pipeline/ga/portfolio.py",
      "RADIAL_SCAN_LEVELS = 25\n", "RADIAL_SCAN_LEVELS = 3\n", ("tests/test_radial.py",),
      "the radial scan's grid is 3 x 3: a narrow resonance falls between its cells"),
    M("radial-scan-starts-adjacent", "pipeline/ga/portfolio.py",
      "            if all(max(abs(a - p), abs(b - q)) > RADIAL_SCAN_GAP\n",
      "            if all(max(abs(a - p), abs(b - q)) >= 0\n", ("tests/test_radial.py",),
      "the radial runs start from the best scan cells even where they are neighbours on one ridge"),
    M("radial-scan-no-budget-cap", "pipeline/ga/portfolio.py",
      "        levels = min(RADIAL_SCAN_LEVELS / np.sqrt(k), np.sqrt(max(share, 0) / k))\n",
      "        levels = RADIAL_SCAN_LEVELS / np.sqrt(k)\n", ("tests/test_radial.py",),
      "the radial scan keeps its 25 x 25 cells on a small budget, leaving the runs nothing"),
    M("directed-grid-64", "pipeline/ga/settings.py",
      "DIRECTED_GRID_NODES = 128\n", "DIRECTED_GRID_NODES = GRID_NODES\n", ("tests/test_radial.py",),
      "a parallel beam on a wall sensor is optimised on 64 x 64 nodes, whose facets decide its resonances"),
    M("directed-grid-any-sensor", "pipeline/ga/settings.py",
      "    return design.source.kind == \"parallel\" and on_wall and optimizer == \"portfolio\"",
      "    return design.source.kind == \"parallel\" and optimizer == \"portfolio\"", ("tests/test_design.py",),
      "a window sensor's paraboloid gets the finer grid too: the same result in 1.3-1.7x the time"),
    M("verify-engines-two-sample", "pipeline/verify/report_json.py",
      "    if pair is not None and \"kernel\" in pair:", "    if False:", ("tests/test_verify_paired.py",),
      "engines_agree compares the part with geometry.json's own trace as two samples: its luck fails good parts"),
    M("verify-face-on-the-wall-plane", "pipeline/verify/paired.py",
      "inset=NODE_MM,", "inset=0.0,", ("tests/test_verify_paired.py",),
      "the face's rays on the walls run on the wall planes, where they slip past the face's edge"),
    M("verify-face-lowest-vertex", "pipeline/verify/paired.py",
      "    snapped = off[np.arange(len(hit)), best] <= SNAP_MM",
      "    snapped = np.isfinite(heights).any(axis=1)\n    best = np.argmin(heights, axis=1)",
      ("tests/test_verify_paired.py",),
      "a node takes the lowest vertex on its vertical line, the back's where the face has none"),
    M("radial-foot-off-the-sensor", "pipeline/ga/radial.py",
      "    return float(p[0]), float(p[1])", "    return float(p[0]), 0.0", ("tests/test_radial.py",),
      "the radial profile's axis stands at the wall's corner, not below the sensor"),
    M("radial-fit-ignores-the-residual", "pipeline/ga/portfolio.py",
      "        ok = (resid <= DISTINCT_RMS * self.height) & (self.screen_fitness > 0)",
      "        ok = self.screen_fitness > 0", ("tests/test_radial.py",),
      "the first radial run starts from the best screened surface, radial or not"),
    M("radial-sensors-in-design-order", "pipeline/ga/portfolio.py",
      "        return order[:RADIAL_SENSORS]", "        return list(range(len(best)))[:RADIAL_SENSORS]",
      ("tests/test_radial.py",), "with many wall sensors the radial runs take the first two, not the best two"),
    M("radial-scan-cells-not-raced", "pipeline/ga/portfolio.py",
      "for k, g, o, _ in self.radial_starts if o.startswith(\"scan cell\")]",
      "for k, g, o, _ in self.radial_starts if False]", ("tests/test_radial.py",),
      "the radial scan's best cells only start runs: a ridge narrower than a run's first step is lost"),
    M("final-race-on-search-grid", "pipeline/ga/portfolio.py",
      "            if self.phase == \"final\" and self.output_decoder is not None:",
      "            if False:", ("tests/test_output_grid.py",),
      "the final race ranks a directed beam's candidates on the optimiser's facets, not the written surface's"),
    M("robust-on-grid-keeps-inner", "pipeline/ga/robust.py",
      "        twin.inner = self.inner.on_grid(x, y)\n", "", ("tests/test_output_grid.py",),
      "the robust evaluator moved to the output grid still traces its parts on the optimiser's grid"),
    M("refine-hands-on-every-mean", "pipeline/ga/portfolio.py",
      "            kept = not self.diffuse and meta[\"best\"] < self.refine_start_fitness\n",
      "            kept = False\n", ("tests/test_radial.py",),
      "a refine run that fell off a narrow resonance still hands its mean, further off, to the next"),
    M("portfolio-no-radial-refine", "pipeline/ga/portfolio.py",
      "RADIAL_REFINE_SHARE = 0.5\n", "RADIAL_REFINE_SHARE = 0.0\n", ("tests/test_radial.py",),
      "a radial winner is refined in the fine chromosome at once, not first in its profile's genes"),
    M("radial-refine-any-start", "pipeline/ga/portfolio.py",
      "            if np.sqrt(np.mean(off ** 2)) <= RADIAL_MATCH_RMS * self.height:",
      "            if True:", ("tests/test_radial.py",),
      "every refine start counts as a radial profile about the first wall sensor"),
    M("portfolio-plane-scan-fixed-photons", "pipeline/ga/portfolio.py",
      "PLANE_MAX_PHOTONS = 64\n", "PLANE_MAX_PHOTONS = PLANE_PHOTONS\n", ("tests/test_portfolio.py",),
      "a faint diffuse cell's plane scan stays on 8 x photons, where its argmax falls on a worse plane"),
    M("portfolio-plane-scan-directed-too", "pipeline/ga/portfolio.py",
      "        if not self.diffuse or not planes.any():", "        if not planes.any():", ("tests/test_portfolio.py",),
      "a parallel beam's plane scan spends up to 64 x photons on planes that are never its result"),
    M("portfolio-no-final-duel", "pipeline/ga/portfolio.py",
      "FINAL_DUEL_ROUNDS = 2\n", "FINAL_DUEL_ROUNDS = 0\n", ("tests/test_portfolio.py",),
      "an undecided final race keeps the plane after its four rounds, the leader never raced alone"),
    M("geometry-crease-seven-points", "pipeline/geometry/heightmesh.py",
      "    if creased.any():\n", "    if False:\n", ("tests/test_geometry.py",),
      "a triangle a clip plane creases is sampled at 7 points only: the crease's chord error falls between them"),
    M("portfolio-no-funnel", "pipeline/ga/portfolio.py",
      "FUNNEL_LEVELS = len(FUNNEL_CAPS) * len(FUNNEL_DEPTHS) * len(FUNNEL_SLOPES)\n", "FUNNEL_LEVELS = 0\n",
      ("tests/test_funnel.py",), "diffuse light on a window sensor gets no funnel genes and no funnel scan"),
    M("portfolio-funnel-genes-ignored", "pipeline/ga/portfolio.py",
      "            z = z - self.funnel.dip(genes[:, chrom.size:chrom.size + FunnelGenes.size])\n",
      "            z = z - 0.0\n", ("tests/test_funnel.py",),
      "the funnel genes are searched but never change a surface"),
    M("funnel-sharp", "pipeline/ga/funnel.py",
      "ROUNDING = 1.1\n", "ROUNDING = 0.0\n", ("tests/test_funnel.py",),
      "the funnel's apex and rim are not rounded: steep funnels break the curvature limit and are never traced"),
    M("funnel-directed-light-too", "pipeline/ga/funnel.py",
      "    return (design.source.kind in (\"isotropic\", \"lambertian\") and",
      "    return (design.source.kind != \"guide\" and",
      ("tests/test_funnel.py",), "a parallel beam on a window sensor gets the funnel genes and scan too"),
    M("portfolio-dominated-runs-kept", "pipeline/ga/portfolio.py",
      "DOMINATED_FRACTION = 0.5\n", "DOMINATED_FRACTION = 0.0\n", ("tests/test_radial.py",),
      "a directed beam's coarse runs far below the leader run on to the end of the search share"),
    M("prepare-planes-wrong-diagonal", "pipeline/trace/grid.py",
      "_set_plane(cell[0], (z10 - z00) / hx, (z11 - z10) / hy,", "_set_plane(cell[0], (z10 - z00) / hx, (z01 - z00) / hy,",
      ("tests/test_prepare_loops.py",),
      "the numba planes give triangle 0 the y-slope of triangle 1 (the wrong half of the cell)"),
    M("prepare-curvature-without-slope", "pipeline/geometry/limits.py",
      "    return max(m, second / (1.0 + first * first) ** 1.5)\n", "    return max(m, second)\n",
      ("tests/test_prepare_loops.py",),
      "the numba curvature is the bare second difference, steep slopes' curves overstated"),
    M("prepare-blend-cubic-skipped", "pipeline/ga/fabrication.py",
      "if h > 0.0 else max(a, b)\n", "if h > 1.0 else max(a, b)\n",
      ("tests/test_prepare_loops.py",),
      "the numba skirt blend takes the plain maximum everywhere: a crease where the skirt meets the surface"),
    M("blas-threads-not-limited", "pipeline/__init__.py",
      "\nlimit_blas_threads()\n", "\n", ("tests/test_blas_threads.py",),
      "BLAS keeps a thread per core, whose spinning takes a core from the tracer after every call"),
    M("blas-kernels-not-pinned", "pipeline/__init__.py",
      "\npin_blas_kernels()", "\n", ("tests/test_blas_threads.py",),
      "OpenBLAS picks its kernels by the CPU: an AVX-512 machine's products differ in the last bits"),
    M("blas-kernels-taken-not-warned", "pipeline/blas_threads.py",
      "        _warn_of_kernels_taken()\n", "        pass\n", ("tests/test_blas_threads.py",),
      "numpy imported before pipeline keeps AVX-512 kernels, and nothing says so"),
    M("libm-radial-basis-by-numpy", "pipeline/ga/radial.py",
      "-libm.power(rho, k)", "-(rho ** k)", ("tests/test_cpu_independence.py",),
      "the radial basis's cube from NumPy's CPU-chosen loop: other bits on an AVX-512 CPU"),
    M("libm-cma-step-by-numpy", "pipeline/ga/cma_search.py",
      "self.sigma *= math.exp(float(min(", "self.sigma *= float(np.exp(min(", ("tests/test_cpu_independence.py",),
      "CMA-ES's step size from NumPy's CPU-chosen exp: other bits on an AVX-512 CPU"),
    M("libm-screen-geomspace-by-numpy", "pipeline/ga/families.py",
      "focal = libm.geomspace(", "focal = np.geomspace(", ("tests/test_cpu_independence.py",),
      "the screen's focal lengths from NumPy's geomspace (its CPU-chosen log and power)"),
    M("output-grid-not-refined", "pipeline/ga/settings.py",
      "OUTPUT_REFINE = 2\n", "OUTPUT_REFINE = 1\n", ("tests/test_output_grid.py",),
      "a parallel beam on a wall sensor's result is written on the optimiser's grid, its facets"),
    M("geometry-floor-raise-always", "pipeline/geometry/smoothing.py",
      "        if short <= 0.0:\n            return row\n", "",
      ("tests/test_geometry.py",),
      "a sensor floor raises the wall's spline two cells past the sensor even where the fit clears it"),
    M("geometry-floor-raise-by-the-shortfall", "pipeline/geometry/smoothing.py",
      "        return min((hull, uniform),\n", "        return min((uniform, uniform),\n",
      ("tests/test_geometry.py", "tests/test_geant4_optics.py"),
      "a sensor floor always lifts the wall's spline by its shortfall, moving a plane at the sensor's top edge"),
    M("geometry-exact-fit-loose", "pipeline/geometry/smoothing.py",
      "EXACT_FITS = (EXACT_FIT_TIGHT_MM, EXACT_FIT_MM)\n", "EXACT_FITS = (EXACT_FIT_MM,)\n",
      ("tests/test_geometry.py",),
      "a buildable surface is fitted through its nodes to 5 um only, and a resonance's part loses 2 %"),
    M("geometry-flat-plane-all-censored", "pipeline/geometry/smoothing.py",
      "    if censored.all():\n", "    if False:\n", ("tests/test_geometry.py",),
      "one flat plane, every node censored, left to the ridge (z = 0): its STEP at a wall sensor's top edge refused"),
    M("step-clip-no-cut-fallback", "pipeline/geometry/export_step.py",
      "        if len(_solids(clipped)) != 1:\n", "        if False:\n", ("tests/test_geometry.py",),
      "OCC's empty common at the floor clip is kept: the STEP comes out short, the part falls back to 5 um"),
    M("smoothing-wall-slope-one-cell", "pipeline/geometry/smoothing.py",
      "    if len(t) - len(nodes) != 6 or reach_mm <= 0.6 * span:", "    if True:", ("tests/test_geometry.py",),
      "max_slope held only over the wall's first cell: on a fine grid a steep user face leaves a knife edge"),
    M("gdml-tiles-float64-tolerance", "pipeline/geometry/gdml.py",
      "TILE_VOLUME_RTOL = 1e-4\n", "TILE_VOLUME_RTOL = 1e-6\n", ("tests/test_gdml.py",),
      "the tiles' volume held to 1e-6 of the part: float32 cuts crash `pipeline shape` on a user's valley"),
    M("step-boolean-no-fuzzy-retry", "pipeline/geometry/export_step.py",
      "    for fuzzy in FUZZY_RETRIES:\n", "    for fuzzy in ():\n", ("tests/test_geometry.py",),
      "a STEP boolean OCC leaves empty is kept: the STEP fails, the part falls back to 5 um"),
    M("export-3mf-dated-now", "pipeline/geometry/export_mesh.py",
      "date_time=ZIP_DATE)", "date_time=__import__(\"time\").localtime()[:6])", tuple(GEOMETRY),
      "the 3MF's entries dated the time of writing: the same mesh, other bytes each run"),
    M("export-step-source-date-epoch-ignored", "pipeline/geometry/export_step.py",
      "    if stamp is not None:\n", "    if False:\n", tuple(GEOMETRY),
      "SOURCE_DATE_EPOCH ignored: the STEP's header carries the time of writing"),
    M("cli-source-date-epoch-unchecked", "pipeline/cli/main.py",
      "        source_date()  # before any command loads scipy, whose numpy.f2py reads it too\n",
      "        pass\n", tuple(MACHINE),
      "a malformed SOURCE_DATE_EPOCH ends in numpy.f2py's traceback"),
    M("geometry-exact-fit-no-fallback", "pipeline/geometry/stage.py",
      "            if not sm.exact or sm.exact_fit_mm == fits[-1]:\n", "            if True:\n",
      ("tests/test_geometry.py",),
      "a part whose tight fit breaks its STEP is refused instead of fitted to the next tolerance"),
    M("geometry-no-face-loss-note", "pipeline/geometry/stage.py",
      "    if a[\"efficiency\"] - b[\"efficiency\"] <= allowed_shortfall(", "    if True or (",
      ("tests/test_geometry.py",),
      "a part whose face loses more light than verify allows is shaped without saying so"),
    # ---- the screened GA (`[ga] screen`, the GA's default) and its known counts -----------
    M("screen-off-by-default", "pipeline/ga/settings.py",
      "    screen: float = setting(0.1,", "    screen: float = setting(1.0,", tuple(SCREEN),
      "`--optimizer ga` is the exact GA again: the paper's budget back to 31-55 min"),
    M("screen-generation-0-screened", "pipeline/ga/run.py",
      "            if ga.screened() and opt.generation >= 0:", "            if ga.screened():", tuple(SCREEN),
      "generation 0 screened too: the elites chosen on 200 photons"),
    M("screen-finalists-keep-the-screening", "pipeline/ga/screen.py",
      "    samples[full] = evaluator.samples(heights[full], seed, photons, known=(screen_photons, samples[full]))\n",
      "    pass\n", tuple(SCREEN), "no finalist traced on all photons: the elites judged on the screening"),
    M("screen-carried-rows-not-final", "pipeline/ga/screen.py",
      "    full[:carried] = True\n", "    full[:0] = True\n", tuple(SCREEN),
      "the elites and the challenger traced in full only when the screening ranks them high"),
    M("screen-tell-ranks-all-together", "pipeline/ga/algorithm.py",
      "        if full is None:\n            order = sign_test.rank(samples)",
      "        if True:\n            order = sign_test.rank(samples)", tuple(SCREEN),
      "a screened generation ranked as one: children on 200 photons compared with finalists on 2,000"),
    M("known-counts-dropped", "pipeline/ga/evaluate.py",
      "        np.add.at(det, (slice(None), where), counts)\n", "        pass\n", tuple(SCREEN),
      "the finalists' screening photons neither traced again nor counted"),
    M("known-counts-in-batch-zero", "pipeline/ga/evaluate.py",
      "        return lo if np.array_equal(lo, hi) else None", "        return 0 * lo if np.array_equal(lo, hi) else None",
      tuple(SCREEN), "known counts placed in the first batch whatever share they are of"),
    M("known-straddling-batches-placed", "pipeline/ga/evaluate.py",
      "        return lo if np.array_equal(lo, hi) else None", "        return lo", tuple(SCREEN),
      "known counts of a batch that straddles two batches of the full request placed in one of them"),
    M("kernel-first-photon-ignored", "pipeline/trace/kernel.py",
      "bmin[ind], bmax[ind], zlo[ind], zhi[ind], key, first + lo, hi - lo,",
      "bmin[ind], bmax[ind], zlo[ind], zhi[ind], key, lo, hi - lo,", tuple(SCREEN),
      "a population traced from a later photon traces the first photons' ids again"),
    M("kernel-first-photon-batched-from-zero", "pipeline/trace/kernel.py",
      "                det[ind, ((first + k) * batches) // n] += 1",
      "                det[ind, (k * batches) // n] += 1", tuple(SCREEN),
      "a later photon counted in the batch its position among the traced ones names"),
    M("decode-signed-zero-kept", "pipeline/ga/chromosome.py",
      "view(np.float64)[..., self._slot] = genes + 0.0", "view(np.float64)[..., self._slot] = genes",
      ("tests/test_ga_chromosome.py",),
      "the one-scatter decode keeps a gene's -0.0, which the complex assembly made 0.0: other bits"),
]


#: Compiled modules no other compiled module calls into: their own cache entries are all a
#: mutant of them invalidates.
NUMBA_LEAVES = {"kernel.py", "mesh.py"}   # interaction.py and sources.py are inlined into both

#: The default run: the mutants issue 11 names, and one of most other areas (a mutant of the shared
#: physics recompiles both engines: ~40 s each here).
QUICK = {"physics-swap-reflector-walls-R", "physics-max-reflections-minus-5", "mesh-sensor-looked-up-off",
         "mesh-reflections-start-at-5", "ga-restore-fresh-rng", "ga-sign-test-reversed", "geometry-thin-shell",
         "verify-min-wall-halved", "verdict-not-run-counts-as-pass", "check-one-sided",
         "cli-drops-broken-commands", "cli-memory-error-traceback"}

#: The bugs issue 11 names, as mutants: each must be killed (docs/testing.md says so).
ISSUE11 = {"physics-swap-reflector-walls-R", "physics-max-reflections-minus-5", "mesh-reflections-start-at-5",
           "mesh-sensor-looked-up-off", "physics-sensor-10pc-smaller", "physics-sensor-efficiency-ignored",
           "ga-restore-fresh-rng", "check-one-sided", "check-tolerance-tripled",
           "check-optimizer-history-ignored", "verdict-not-run-counts-as-pass", "cli-drops-broken-commands",
           "cli-disk-full-traceback", "cli-memory-error-traceback"}


def copy_tree(dest: Path) -> None:
    """The repository's files (and pipeline's numba caches) into `dest`, modification times kept."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    for cache in (ROOT / "pipeline").rglob("__pycache__"):
        shutil.copytree(cache, dest / cache.relative_to(ROOT), dirs_exist_ok=True, copy_function=shutil.copy2)


def run_mutant(m: Mutant, tree: Path, timeout: float, every_test: bool = False) -> dict:
    path = tree / m.file
    original = path.read_text(encoding="utf-8")
    stat = path.stat()
    if original.count(m.old) != 1:
        return {"result": "stale", "detail": f"snippet found {original.count(m.old)} times in {m.file}",
                "seconds": 0.0}
    cache = path.parent / "__pycache__"
    saved = Path(tempfile.mkdtemp(prefix="mutant-cache-"))
    if cache.is_dir():
        shutil.copytree(cache, saved / "c", copy_function=shutil.copy2)
        # numba keys a cached function on its own file only: a mutant of sources.py would leave
        # kernel.py's compiled copy of the unmutated sources in place.  Unless the mutated file is
        # one that no other compiled module calls into, compile the package afresh.
        if path.name not in NUMBA_LEAVES:
            for stale in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
                stale.unlink()
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    try:
        path.write_text(original.replace(m.old, m.new), encoding="utf-8")
        try:
            first = [] if every_test else ["-x"]
            p = subprocess.run([sys.executable, "-m", "pytest", *first, "-q", "-p", "no:cacheprovider",
                                *m.tests], cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"result": "killed", "detail": f"timeout after {timeout:.0f} s",
                    "seconds": time.perf_counter() - t0}
        if p.returncode != 0:
            failed = [f[1] for f in re.finditer(r"^(?:FAILED|ERROR) (\S+)", p.stdout, re.M)]
            detail = ", ".join(failed) if failed else (p.stdout + p.stderr).strip().splitlines()[-1][:120]
            return {"result": "killed", "detail": detail, "seconds": time.perf_counter() - t0}
        if m.check:
            c = subprocess.run([sys.executable, "-m", "pipeline", *m.check], cwd=tree, env=env,
                               capture_output=True, text=True, timeout=timeout)
            if c.returncode != 0:
                last = [line for line in (c.stdout + c.stderr).splitlines() if " FAIL " in line]
                return {"result": "killed", "detail": "pipeline check: " + (
                    last[0].split()[0] + " " + last[0].split()[1] if last else f"exit {c.returncode}"),
                    "seconds": time.perf_counter() - t0}
        return {"result": "SURVIVED", "detail": "every test passed", "seconds": time.perf_counter() - t0}
    finally:
        path.write_text(original, encoding="utf-8")
        os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))   # the numba caches stay valid
        if (saved / "c").is_dir():
            shutil.rmtree(cache, ignore_errors=True)
            shutil.copytree(saved / "c", cache, copy_function=shutil.copy2)
        shutil.rmtree(saved, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="every mutant (about 25 minutes on 2 cores), not only the quick set")
    ap.add_argument("--only", default="", help="run the mutants whose name starts with this (any set)")
    ap.add_argument("--list", action="store_true", help="list the mutants and stop")
    ap.add_argument("--markdown", action="store_true", help="print the results as a markdown table")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per mutant before it counts as killed")
    ap.add_argument("--every-test", action="store_true",
                    help="run all of a mutant's tests (not stopping at the first failure) and name every one that fails")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if m.name.startswith(args.only) and (args.all or args.only or m.name in QUICK)]
    if args.list:
        for m in chosen:
            print(f"{m.name:36s} {m.file:36s} {m.why}")
        return 0
    results = []
    with tempfile.TemporaryDirectory(prefix="mutants-") as tmp:
        tree = Path(tmp)
        copy_tree(tree)
        for m in chosen:
            r = run_mutant(m, tree, args.timeout, args.every_test)
            results.append((m, r))
            print(f"{m.name:36s} {r['result']:8s} {r['seconds']:6.1f} s  {r['detail']}", flush=True)
    killed = sum(r["result"] == "killed" for _, r in results)
    counted = sum(r["result"] in ("killed", "SURVIVED") for _, r in results)
    stale = [m.name for m, r in results if r["result"] == "stale"]
    print(f"kill rate: {killed} of {counted} mutants ({100 * killed / max(counted, 1):.0f} %)"
          + (f"; stale (update them): {', '.join(stale)}" if stale else "")
          + f"; {sum(r['seconds'] for _, r in results):.0f} s")
    missed = [m.name for m, r in results if m.name in ISSUE11 and r["result"] != "killed"]
    if missed:
        print(f"issue 11's mutants not killed: {', '.join(missed)}")
    if args.markdown:
        print("\n| mutant | issue 11 names it | what it breaks | result | killed by |\n|---|---|---|---|---|")
        for m, r in results:
            print(f"| `{m.name}` | {'yes' if m.name in ISSUE11 else ''} | {m.why} | {r['result']} | "
                  f"{r['detail'] if r['result'] == 'killed' else '-'} |")
    return 0 if not stale and not missed else 1


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Issue 17's experiment: constant against gauss-markov strip corrections on simulated blocks
whose trajectory error is a first-order Gauss-Markov process (σ 8 cm / 0.005°, τ given).

For each seed: simulate five parallel strips with control planes, extract the planes, adjust
with each correction model, and measure the adjusted points' RMS error against the true points
(truth/L0k_points.las), horizontally (radial) and vertically. The noise floor is the same noisy
observations georeferenced with the true sensor and the true trajectory (truth/). Points are
matched by GPS time and return number. The figures printed (and written as JSON with --json)
are the ratios RMS / floor.

    python3 benches/drift_block.py --seeds 1 2 3 --tau 20 --work /tmp/drift

It works in blocks it simulates under --work and rewrites their project.toml (the [adjust]
table), control_planes.csv (--control) and out/ on every run: point it at no real project.

Needs target/release/rigor (cargo build --release), numpy and laspy (test oracles only).
"""

import argparse
import json
import os
import re
import subprocess
import sys

import laspy
import numpy as np

RIGOR = os.environ.get("RIGOR_BIN") or os.path.join(os.path.dirname(__file__), "..", "target", "release", "rigor")
CALIBRATION = ["scan_angle_offset", "scan_angle_scale", "boresight_x", "boresight_y", "boresight_z"]
STRIP_KINDS = ["north", "east", "down", "roll", "pitch", "heading"]


POSITION_SIGMA_M = 0.08
ATTITUDE_SIGMA_DEG = 0.005


def sim_toml(seed, tau, length, buildings, shared, site, noise_seed=None):
    # Trees, ramps and embankments at the default scene's density (150, 4 and 2 on 900 m × 900 m).
    area = (site / 900.0) ** 2
    return f"""seed = {seed}
[site]
size_m = [{site}, {site}]
[scene]
buildings = {buildings}
trees = {round(150 * area)}
ramps = {round(4 * area)}
embankments = {round(2 * area)}
[flight]
strips = 5
cross_strips = 0
second_height_strips = 0
length_m = {length}
[scanner]
pulse_rate_hz = 50000.0
[errors]
lever_arm_m = [0.0, 0.0, 0.0]
range_offset_m = 0.0
strip_position_m = [0.0, 0.0, 0.0]
strip_attitude_deg = [0.0, 0.0, 0.0]
[noise]
position_m = [{POSITION_SIGMA_M}, {POSITION_SIGMA_M}, {POSITION_SIGMA_M}]
attitude_deg = [{ATTITUDE_SIGMA_DEG}, {ATTITUDE_SIGMA_DEG}, {ATTITUDE_SIGMA_DEG}]
correlation_time_s = {tau}
shared_across_strips = {"true" if shared else "false"}
""" + ("" if noise_seed is None else f"seed = {noise_seed}\n")


def run(*args):
    r = subprocess.run([RIGOR, *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"rigor {' '.join(args)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r.stdout


def points(path):
    las = laspy.read(path)
    key = np.lexsort((np.asarray(las.return_number), np.asarray(las.gps_time)))
    xyz = np.vstack([las.x, las.y, las.z]).T[key]
    return np.asarray(las.gps_time)[key], xyz


def errors(block, folder, strips, suffix):
    """Horizontal and vertical RMS error against the truth over every strip."""
    dh2, dz2, n = 0.0, 0.0, 0
    for s in strips:
        t_true, p_true = points(os.path.join(block, "truth", f"{s}_points.las"))
        t, p = points(os.path.join(folder, f"{s}{suffix}"))
        if len(t) != len(t_true) or not np.array_equal(t, t_true):
            sys.exit(f"{folder}/{s}{suffix}: {len(t)} points, truth {len(t_true)}: not matched")
        d = p - p_true
        dh2 += float(np.sum(d[:, 0] ** 2 + d[:, 1] ** 2))
        dz2 += float(np.sum(d[:, 2] ** 2))
        n += len(t)
    return np.sqrt(dh2 / n), np.sqrt(dz2 / n)


def sbet(path):
    return np.fromfile(path, dtype="<f8").reshape(-1, 17)


def true_errors(block, strip):
    """GPS time and the trajectory error true − believed per strip kind (north, east, down m;
    roll, pitch, heading °): what a strip correction should find."""
    b, t = sbet(os.path.join(block, f"{strip}.out")), sbet(os.path.join(block, "truth", f"{strip}.out"))
    r = 6378137.0
    e = np.vstack([(t[:, 1] - b[:, 1]) * r, (t[:, 2] - b[:, 2]) * r * np.cos(b[:, 1]), b[:, 3] - t[:, 3],
                   *(np.degrees(t[:, c] - b[:, c]) for c in (7, 8, 9))]).T
    return b[:, 0], e


def z_scores(block, doc, strips, kinds):
    """z = (estimate − truth) / σ of every estimated calibration parameter and strip
    correction: knots against the true error at the knot's time, a constant strip's value
    against the true error's mean over the strip's knots' span (its plane points' span)."""
    truth = json.load(open(os.path.join(block, "truth.json")))["corrections"]
    z = {}
    for name, p in doc["parameters"].items():
        if name in truth:
            z.setdefault(name, []).append((p["value"] - truth[name]) / p["sigma"])
    for s in strips:
        if s not in doc["strips"]:
            continue  # the fixed strip under constant corrections: nothing estimated
        entry = doc["strips"][s]
        times, err = true_errors(block, s)
        for kind in kinds:
            key = next(k for k in entry if k.startswith(kind + "_"))
            col = STRIP_KINDS.index(kind)
            if "knots" in entry:
                knots = entry["knots"]
                tk = np.asarray(knots["time"])
                true = np.interp(tk, times, err[:, col])
                est, sig = np.asarray(knots[key]["value"]), np.asarray(knots[key]["sigma"])
            else:
                span = doc.get("strip_spans", {}).get(s)
                true = np.array([np.mean(err[:, col])]) if span is None else np.array([np.mean(err[(times >= span[0]) & (times <= span[1]), col])])
                est, sig = np.array([entry[key]["value"]]), np.array([entry[key]["sigma"]])
            z.setdefault(f"strip_{kind}", []).extend(((est - true) / sig).tolist())
    return z


def set_adjust(project, model, fixed, kinds, extra="", apart=False, control=True):
    """Rewrite the project's [adjust]: the estimated kinds, the correction model, and L01 fixed
    or (with the control planes as datum) no strip fixed."""
    text = open(project).read()
    text = re.sub(r"fixed_strip = \"[^\"]*\"\n", "", text)
    if apart:
        text = text.replace("strips_share_trajectory_error = true\n", "")
    if not control:
        text = re.sub(r"control_(planes|outlines) = \"[^\"]*\"\n", "", text)
    elif "control_planes =" not in text:
        text = text.replace("[adjust]\n", "[adjust]\ncontrol_planes = \"control_planes.csv\"\n", 1)
    if fixed:
        extra = 'fixed_strip = "L01"\n' + extra
    estimate = CALIBRATION + [f"strip_{k}" for k in kinds]
    text = re.sub(r"estimate = \[[^\]]*\]", "estimate = [" + ", ".join(f'"{e}"' for e in estimate) + "]", text)
    text = re.sub(r"strip_corrections = \"[^\"]*\"\n", "", text)
    text = re.sub(r"knot_spacing_s = [^\n]*\n", "", text)
    text = re.sub(r"covariance_trajectory_error = [^\n]*\n", "", text)
    text = text.replace("[adjust]\n", f"[adjust]\nstrip_corrections = \"{model}\"\n{extra}", 1)
    # Both models get the trajectory error's own σ as the strip corrections' prior (for
    # gauss-markov the process σ, for constant the σ of a strip's mean error, nearly the same
    # for strips shorter than τ): the default 1 m / 0.1° leaves a block with few control
    # planes free to swing.
    text = re.sub(r"\[adjust.prior_sigma\]\n(?:[a-z_]+ = [^\n]*\n)*", "", text)
    prior = "".join(f"strip_{k} = {POSITION_SIGMA_M}\n" for k in ("north", "east", "down"))
    prior += "".join(f"strip_{k} = {ATTITUDE_SIGMA_DEG}\n" for k in ("roll", "pitch", "heading"))
    text = text.replace("[output]\n", f"[adjust.prior_sigma]\n{prior}\n[output]\n", 1)
    open(project, "w").write(text)


def before(block, strips):
    """The points as the user's trajectory and nominal sensor give them, unadjusted."""
    return georef_all(block, strips, "before", "", "sensor.toml")


def write_control(block, per_class, seed):
    """Control planes as the simulator picks them (flat roofs and embankment tops, roof faces
    sloped ≥ 10°, ramps; 1 cm σ), but up to `per_class` of each instead of 4, with their
    outlines: the files the project names are rewritten."""
    planes = json.load(open(os.path.join(block, "planes.json")))["planes"]
    rng = np.random.default_rng(seed)
    taken = {1: 0, 2: 0, 3: 0}
    lines = ["id,nx,ny,nz,d,sigma_d"]
    outlines = ["id,x,y"]
    for p in planes:
        kind, slope = p["kind"], p["slope_deg"]
        cls = 1 if kind in ("roof_flat", "embankment_top") else 2 if kind in ("roof_gable", "roof_hip") and slope >= 10 else 3 if kind == "ramp" else 0
        if cls == 0 or taken[cls] >= per_class:
            continue
        taken[cls] += 1
        n, d = p["crs"]["normal"], p["crs"]["d"] + 0.01 * rng.standard_normal()
        lines.append(f"P{p['id']},{n[0]!r},{n[1]!r},{n[2]!r},{d!r},0.01")
        outlines += [f"P{p['id']},{v[0]!r},{v[1]!r}" for v in p["crs"]["outline"]]
    open(os.path.join(block, "control_planes.csv"), "w").write("\n".join(lines) + "\n")
    # The surveyed facets' outlines: without them an infinite control plane also takes the
    # ground where the terrain rises to a roof's height.
    open(os.path.join(block, "control_outlines.csv"), "w").write("\n".join(outlines) + "\n")
    return len(lines) - 1


def floor_tie_residual(block):
    """The tie-plane residual RMS of the noise floor: the block's observations with the true
    trajectories and the true sensor, its own planes extracted, before any adjustment."""
    cache = os.path.join(block, "floor_tie.json")
    if os.path.exists(cache):
        return json.load(open(cache))["rms_ds_m"]
    text = open(os.path.join(block, "project.toml")).read()
    text = re.sub(r'trajectory = "([^"]+)"', r'trajectory = "truth/\1"', text)
    text = text.replace('sensor = "sensor.toml"', 'sensor = "truth/sensor.toml"')
    text = re.sub(r'dir = "[^"]*"', 'dir = "out_floor"', text)
    text = re.sub(r"control_planes = \"[^\"]*\"\n", "", text)
    project = os.path.join(block, "project_floor.toml")
    open(project, "w").write(text)
    run("planes", "--project", project)
    run("adjust", "--project", project, "--no-strips", "--estimate", "scan_angle_offset",
        "--strip-corrections", "constant")
    doc = json.load(open(os.path.join(block, "out_floor", "adjustment.json")))
    rms = doc["verification"]["before"]["rms_ds_m"]
    json.dump({"rms_ds_m": rms}, open(cache, "w"))
    return rms


def floor(block, strips):
    """The same observations with the true trajectory and true sensor."""
    return georef_all(block, strips, "floor", "truth", os.path.join("truth", "sensor.toml"))


def georef_all(block, strips, name, trajectories, sensor):
    out = os.path.join(block, name)
    os.makedirs(out, exist_ok=True)
    project = open(os.path.join(block, "project.toml")).read()
    crs = re.search(r'crs = "([^"]*)"', project).group(1)
    for s in strips:
        dst = os.path.join(out, f"{s}.las")
        if not os.path.exists(dst):
            run("georef", "--trajectory", os.path.join(block, trajectories, f"{s}.out"),
                "--observations", os.path.join(block, f"{s}.obs"),
                "--sensor", os.path.join(block, sensor),
                "--crs", crs, "-o", dst)
    return errors(block, out, strips, ".las")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--tau", type=float, default=20.0)
    ap.add_argument("--length", type=float, default=900.0)
    ap.add_argument("--buildings", type=int, default=60)
    ap.add_argument("--site", type=float, default=900.0,
                    help="the scene's edge (m), centred on the block: the default 900 m covers the "
                         "middle strip and the inner halves of its neighbours only (the five strips "
                         "span about 1 500 m across); 1 900 covers the whole block")
    ap.add_argument("--no-control", action="store_true",
                    help="no control planes, L01's mean fixed: relative accuracy (tie-plane residuals against the floor's)")
    ap.add_argument("--apart", action="store_true",
                    help="adjust as if the strips' errors were independent (drop strips_share_trajectory_error)")
    ap.add_argument("--shared", action="store_true",
                    help="one trajectory error process across the flight (strips back to back); "
                         "the project then says strips_share_trajectory_error = true")
    ap.add_argument("--noise-seed", type=int,
                    help="the noise streams' seed (the scene, flight and injected errors stay the "
                         "block seed's): a Monte Carlo of one scene")
    ap.add_argument("--models", nargs="+", default=["constant", "gauss-markov"],
                    help="correction models, each run on the same planes; MODEL/COUNTED also sets "
                         "[adjust] covariance_trajectory_error = COUNTED (gauss-markov/knot-residual)")
    ap.add_argument("--kinds", nargs="+", default=STRIP_KINDS, help="strip correction kinds to estimate")
    ap.add_argument("--control", type=int, help="control planes per class (default: the simulator's 4)")
    ap.add_argument("--fixed", action="store_true", help="fix L01 (default: control planes only)")
    ap.add_argument("--infinite-control", action="store_true",
                    help="control planes without their outlines (infinite planes: how control was matched before outlines were read)")
    ap.add_argument("--work", default="/tmp/rigor-drift")
    ap.add_argument("--json")
    a = ap.parse_args()
    rows = []
    for seed in a.seeds:
        site = "" if a.site == 900.0 else f"_site{a.site:g}"
        block = os.path.join(a.work, f"tau{a.tau:g}_b{a.buildings}{site}{'_shared' if a.shared else ''}_seed{seed}{'' if a.noise_seed is None else f'_noise{a.noise_seed}'}")
        if not os.path.exists(os.path.join(block, "project.toml")):
            os.makedirs(a.work, exist_ok=True)
            cfg = os.path.join(a.work, f"sim_{seed}.toml")
            open(cfg, "w").write(sim_toml(seed, a.tau, a.length, a.buildings, a.shared, a.site, a.noise_seed))
            run("simulate", "--config", cfg, "-o", block)
        strips = sorted(re.findall(r'name = "([^"]+)"', open(os.path.join(block, "project.toml")).read()))
        project = os.path.join(block, "project.toml")
        if a.control:
            print(f"{write_control(block, a.control, seed)} control planes", flush=True)
        # Control planes attach to tie planes in `rigor planes`: the project says whether
        # there are any before the planes are extracted.
        text = open(project).read()
        text = re.sub(r"control_(planes|outlines) = \"[^\"]*\"\n", "", text)
        if not a.no_control:
            outlines = "" if a.infinite_control else "control_outlines = \"control_outlines.csv\"\n"
            text = text.replace("[adjust]\n", "[adjust]\ncontrol_planes = \"control_planes.csv\"\n" + outlines, 1)
        open(project, "w").write(text)
        if a.control or a.no_control or not os.path.exists(os.path.join(block, "out", "planes.json")):
            run("planes", "--project", project)
        fh, fz = floor(block, strips)
        row = {"seed": seed, "tau_s": a.tau, "floor_h_m": fh, "floor_v_m": fz}
        if a.no_control:
            row["floor_tie_rms_m"] = floor_tie_residual(block)
        bh, bz = before(block, strips)
        row["before"] = {"rms_h_m": bh, "rms_v_m": bz, "ratio_h": bh / fh, "ratio_v": bz / fz}
        print(f"seed {seed} τ {a.tau:g} s {'before':>12}: H {bh:.4f} m ({bh / fh:.2f}× floor {fh:.4f}), "
              f"V {bz:.4f} m ({bz / fz:.2f}× floor {fz:.4f})", flush=True)
        for model in a.models:
            name, _, counted = model.partition("/")
            extra = f'covariance_trajectory_error = "{counted}"\n' if counted else ""
            set_adjust(project, name, a.fixed or a.no_control, a.kinds, extra=extra, apart=a.apart,
                       control=not a.no_control)
            log = run("adjust", "--project", project)
            doc = json.load(open(os.path.join(block, "out", "adjustment.json")))
            adjusted = os.path.join(block, "out", "adjusted")
            suffix = ".laz" if os.path.exists(os.path.join(adjusted, f"{strips[0]}.laz")) else ".las"
            h, z = errors(block, adjusted, strips, suffix)
            zs = z_scores(block, doc, strips, a.kinds)
            rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in zs.items()}
            pooled = float(np.sqrt(np.mean(np.square(np.concatenate([np.asarray(v) for v in zs.values()])))))
            row[model] = {"rms_z": rms, "pooled_rms_z": pooled,"rms_h_m": h, "rms_v_m": z, "ratio_h": h / fh, "ratio_v": z / fz,
                          "sigma0": doc["sigma0"], "control_planes_used": doc["control_planes_used"],
                          "planes_used": doc["planes_used"]}
            tie = doc["verification"]
            row[model]["tie_rms_before_m"] = tie["before"]["rms_ds_m"]
            row[model]["tie_rms_after_m"] = tie["after"]["rms_ds_m"]
            if a.no_control:
                print(f"seed {seed} τ {a.tau:g} s {model:>12}: tie-plane residual RMS {tie['before']['rms_ds_m']:.4f} → "
                      f"{tie['after']['rms_ds_m']:.4f} m (floor {row['floor_tie_rms_m']:.4f} m, "
                      f"{tie['after']['rms_ds_m'] / row['floor_tie_rms_m']:.2f}×)", flush=True)
            print(f"seed {seed} τ {a.tau:g} s {model:>12}: H {h:.4f} m ({h / fh:.2f}× floor {fh:.4f}), "
                  f"V {z:.4f} m ({z / fz:.2f}× floor {fz:.4f}), σ̂0 {doc['sigma0']:.3f}, "
                  f"{doc['planes_used']} tie planes, {doc['control_planes_used']} with control; pooled RMS z {pooled:.2f} "
                  + " ".join(f"{k.removeprefix('strip_')} {v:.2f}" for k, v in rms.items()), flush=True)
            if "--verbose" in sys.argv:
                print(log)
        rows.append(row)
    if a.json:
        json.dump(rows, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()

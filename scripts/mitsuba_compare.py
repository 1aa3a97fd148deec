#!/usr/bin/env python3
"""Issue 12's comparison with Mitsuba 3, reproducible: ratio tracking through a 40 x 24 x 16
`.vol` grid, Mitsuba 3 (an llvm variant) against the crate's estimators, on one ray and on a
wavefront of rays, one thread pinned to one core. See docs/mitsuba.md.

    python3 -m pip install mitsuba==3.9.1     # and Debian's libllvm19 for the llvm variants
    python3 scripts/mitsuba_compare.py         # builds examples/peers, prints the tables

What it does, in one process pinned to one core (`--core`, default 1; the children inherit
the affinity):

1. `peers write-vol` writes the blob of examples/throughput.rs as a Mitsuba `.vol` file
   with the crate's writer; both sides read that file (`VoxelGrid::read_vol`, `gridvolume`).
2. `peers single` and `peers wave` time the crate's rows (one-thread rayon pool, best of 3)
   and give the ray, the exact transmittances, the per-pixel images and a few probe
   densities.
3. Mitsuba 3: the file as a `gridvolume` (trilinear, clamp, `to_world` mapping the unit
   cube onto the crate's bounds) inside a `heterogeneous` medium (sigma_t = the grid,
   scale 1), and ratio tracking written as volpath's transmittance loop: a `dr.while_loop`
   over the lanes, `medium.sample_interaction` for the next tentative collision at the
   (global) majorant, whose `mei.sigma_t` is the lookup, `weight *= 1 - sigma_t / sigma_maj`
   until the ray leaves the box. Dr.Jit runs on one thread (`dr.set_thread_count(1)`); a
   warm-up run compiles the kernel, the best of 3 timed runs after it is reported.
4. Checks, failing the script (exit status 1) when one does not hold: Mitsuba's densities at
   the probe points equal the crate's; every single-ray mean (crate and Mitsuba) is within
   its Sidak-corrected z threshold (family-wise alpha 0.01) of the exact transmittance; on
   the wavefront, every image's block means (16 x 16 pixel blocks, and the whole image)
   agree with the exact image's and the crate's images with Mitsuba's within their standard
   errors (Sidak over all the blocks and images at alpha 0.01). The standard errors come from
   the per-pixel sample variances, except for images of 0s and 1s (delta tracking), whose
   variance under the hypothesis is T (1 - T) of the exact T (see `main`).

Rates are per second of wall-clock time and per CPU second (the crate: of the pool's thread,
from /proc/thread-self/schedstat; Mitsuba: of the process, `time.process_time`), each the
best of `--reps` runs; the CPU rate is what the one core delivers whatever else runs on it,
and efficiency, 1 / (variance x CPU seconds per estimate), uses it. On the wavefront the
variance is the mean over pixels of the per-pixel sample variance (`--spp` estimates a
pixel).
"""

import argparse
import json
import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path
from statistics import NormalDist

ROOT = Path(__file__).resolve().parent.parent
ALPHA = 0.01


def sidak_z(tests):
    """The two-sided z threshold of one of `tests` tests at family-wise level ALPHA."""
    a = 1.0 - (1.0 - ALPHA) ** (1.0 / tests)
    return NormalDist().inv_cdf(1.0 - a / 2.0)


def run_peers(binary, *args):
    out = subprocess.run([str(binary), *map(str, args)], check=True, capture_output=True, text=True)
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def read_images(path):
    data = Path(path).read_bytes()
    count, pixels = struct.unpack_from("<II", data, 0)
    at, images = 8, {}
    for _ in range(count):
        (length,) = struct.unpack_from("<I", data, at)
        at += 4
        name = data[at : at + length].decode()
        at += length
        pairs = struct.unpack_from("<%dd" % (2 * pixels), data, at)
        at += 16 * pixels
        images[name] = (list(pairs[0::2]), list(pairs[1::2]))
    return images


class Mitsuba:
    """Ratio tracking through the `.vol` file in one Mitsuba 3 variant."""

    def __init__(self, variant, vol, bounds_min, bounds_max):
        import drjit as dr
        import mitsuba as mi

        mi.set_variant(variant)
        dr.set_thread_count(1)
        self.dr, self.mi, self.variant = dr, mi, variant
        extent = [hi - lo for lo, hi in zip(bounds_min, bounds_max)]
        to_world = mi.ScalarTransform4f().translate(bounds_min).scale(extent)
        self.medium = mi.load_dict(
            {
                "type": "heterogeneous",
                "albedo": 0.5,
                "scale": 1.0,
                "sigma_t": {
                    "type": "gridvolume",
                    "filename": str(vol),
                    "filter_type": "trilinear",
                    "wrap_mode": "clamp",
                    "to_world": to_world,
                },
            }
        )
        self.f64 = dr.float64_array_t(mi.Float)

    def densities(self, points):
        dr, mi = self.dr, self.mi
        mei = dr.zeros(mi.MediumInteraction3f, len(points))
        mei.p = mi.Point3f(*([p[a] for p in points] for a in range(3)))
        _, _, sigma_t = self.medium.get_scattering_coefficients(mei)
        return [float(x) for x in sigma_t[0]]

    def ratio_tracking(self, o, d, maxt, seed):
        """Ratio tracking along rays `o + t d`, `t` in `[0, maxt]` (`d` unit): the weights
        and the lookups (tentative collisions inside the box) per lane."""
        dr, mi = self.dr, self.mi
        medium = self.medium
        n = dr.width(o)
        channel = mi.UInt32(0)

        def cond(o, maxt, weight, lookups, active, rng):
            return active

        def body(o, maxt, weight, lookups, active, rng):
            ray = mi.Ray3f(o, d)
            ray.maxt = maxt
            mei = medium.sample_interaction(ray, rng.next_float32(), channel, active)
            hit = active & dr.isfinite(mei.t)
            sigma_t = mei.sigma_t[0]
            sigma_maj = mei.combined_extinction[0]
            weight = dr.select(hit, weight * (1.0 - sigma_t / sigma_maj), weight)
            lookups = dr.select(hit, lookups + 1, lookups)
            o = dr.select(hit, mei.p, o)
            maxt = dr.select(hit, maxt - mei.t, maxt)
            return o, maxt, weight, lookups, hit, rng

        state = (
            mi.Point3f(o),
            mi.Float(maxt),
            dr.full(mi.Float, 1.0, n),
            dr.zeros(mi.UInt32, n),
            dr.full(mi.Bool, True, n),
            mi.PCG32(size=n, initstate=seed),
        )
        _, _, weight, lookups, _, _ = dr.while_loop(state, cond, body)
        return weight, lookups

    def timed(self, make, reps):
        """A warm-up run (compiles the kernel), then the best wall time and the best CPU time
        of the process (all its threads) of `reps` runs."""
        dr = self.dr
        best, out = (math.inf, math.inf), None
        for rep in range(reps + 1):
            start, cpu = time.perf_counter(), time.process_time()
            weight, lookups = make()
            dr.eval(weight, lookups)
            dr.sync_thread()
            elapsed = (time.perf_counter() - start, time.process_time() - cpu)
            if rep > 0:
                best = (min(best[0], elapsed[0]), min(best[1], elapsed[1]))
            out = (weight, lookups)
        return best, out

    def moments(self, weight, lookups):
        dr = self.dr
        w = self.f64(weight)
        n = dr.width(w)
        mean = dr.mean(w)[0]
        var = (dr.sum(w * w)[0] - n * mean * mean) / (n - 1)
        return mean, var, dr.mean(self.f64(lookups))[0]

    def single(self, setup, n, reps):
        mi = self.mi
        o = mi.Point3f(*[[x] * n for x in setup["origin"]])
        d = mi.Vector3f(*setup["dir"])
        secs, (weight, lookups) = self.timed(
            lambda: self.ratio_tracking(o, d, mi.Float(setup["t_max"]), 1), reps
        )
        mean, var, look = self.moments(weight, lookups)
        return {
            "side": "mitsuba",
            "row": "Mitsuba 3 %s, ratio tracking, global majorant" % self.variant,
            "n": n,
            "est_per_s": n / secs[0],
            "est_per_cpu_s": n / secs[1],
            "lookups": look,
            "variance": var,
            "mean": mean,
            "se": math.sqrt(var / n),
        }

    def wave(self, setup, bounds_min, bounds_max, reps):
        dr, mi = self.dr, self.mi
        px, spp = setup["pixels"], setup["spp"]
        n = px * px * spp
        pixel = dr.arange(mi.UInt32, n) // spp
        i, j = pixel % px, pixel // px
        # The crate's rays, in f32 as it computes them: lo + (i + 0.5) / px * extent.
        ext = [hi - lo for lo, hi in zip(bounds_min, bounds_max)]
        x = mi.Float(bounds_min[0]) + (mi.Float(i) + 0.5) / px * ext[0]
        y = mi.Float(bounds_min[1]) + (mi.Float(j) + 0.5) / px * ext[1]
        o = mi.Point3f(x, y, mi.Float(setup["z0"]))
        d = mi.Vector3f(0.0, 0.0, 1.0)
        secs, (weight, lookups) = self.timed(
            lambda: self.ratio_tracking(o, d, mi.Float(setup["t_max"]), 3), reps
        )
        w = self.f64(weight)
        s1 = dr.block_sum(w, spp)
        s2 = dr.block_sum(w * w, spp)
        mean = s1 / spp
        var = (s2 - spp * mean * mean) / (spp - 1)
        mean, var = [float(v) for v in mean], [max(float(v), 0.0) for v in var]
        row = {
            "side": "mitsuba",
            "row": "Mitsuba 3 %s, ratio tracking, global majorant" % self.variant,
            "n": n,
            "est_per_s": n / secs[0],
            "est_per_cpu_s": n / secs[1],
            "lookups": dr.mean(self.f64(lookups))[0],
            "variance": sum(var) / len(var),
        }
        return row, (mean, var)


def is_binary(mean, var, spp):
    """Whether every pixel's `spp` estimates are 0 or 1, from their mean and sample
    variance: then `spp mean` is a whole number and the variance `spp mean (1 - mean) / (spp - 1)`."""
    for m, v in zip(mean, var):
        ones = m * spp
        if abs(ones - round(ones)) > 1e-6 or abs(v - spp * m * (1.0 - m) / (spp - 1)) > 1e-9:
            return False
    return True


def block_tests(a, b, spp, px, block):
    """z-scores of the differences of two images' means over `block` x `block` pixel
    blocks and over the whole image (`None` for a block where both variances are 0, with
    the largest absolute difference there)."""
    (ma, va), (mb, vb) = a, b
    out = []
    regions = [
        [(bj + j) * px + bi + i for j in range(block) for i in range(block)]
        for bj in range(0, px, block)
        for bi in range(0, px, block)
    ]
    regions.append(range(px * px))
    for r in regions:
        k = len(r)
        diff = sum(ma[p] - mb[p] for p in r) / k
        var = sum(va[p] + vb[p] for p in r) / spp / (k * k)
        if var > 0:
            out.append((diff / math.sqrt(var), None))
        else:
            out.append((None, max(abs(ma[p] - mb[p]) for p in r)))
    return out


def efficiency(row):
    """1 / (variance x CPU seconds per estimate)."""
    return row["est_per_cpu_s"] / row["variance"]


def table(rows, reference):
    ref = efficiency(reference)
    lines = [
        "| configuration | structure | M est/s | M est/CPU s | lookups | variance | efficiency | vs Mitsuba |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        e = efficiency(r)
        lines.append(
            "| %s | %s | %.2f | %.2f | %.1f | %.3g | %.2g | %.3gx |"
            % (r["row"], r.get("structure", "global"), r["est_per_s"] / 1e6,
               r["est_per_cpu_s"] / 1e6, r["lookups"], r["variance"], e, e / ref)
        )
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--core", type=int, default=1, help="the core to pin to (-1: no pinning)")
    ap.add_argument("--variants", default="llvm_ad_rgb,llvm_ad_mono",
                    help="Mitsuba variants, comma separated; the first is the reference")
    ap.add_argument("--n", type=int, default=1 << 20, help="single-ray estimates per run")
    ap.add_argument("--pixels", type=int, default=256)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--block", type=int, default=16, help="side of the wavefront's test blocks")
    ap.add_argument("--out", type=Path, default=ROOT / "target" / "mitsuba_compare")
    ap.add_argument("--no-build", action="store_true", help="use target/release/examples/peers as built")
    args = ap.parse_args()
    if args.pixels % args.block:
        sys.exit("--pixels must be a multiple of --block")

    if args.core >= 0:
        os.sched_setaffinity(0, {args.core})
    if not args.no_build:
        subprocess.run(["cargo", "build", "--release", "--example", "peers"], cwd=ROOT, check=True)
    binary = ROOT / "target" / "release" / "examples" / "peers"
    args.out.mkdir(parents=True, exist_ok=True)
    vol = args.out / "blob.vol"
    images_path = args.out / "images.bin"
    run_peers(binary, "write-vol", vol)

    single = run_peers(binary, "single", vol, "--n", args.n, "--reps", args.reps)
    setup, crate_single = single[0], single[1:]
    wave = run_peers(binary, "wave", vol, "--pixels", args.pixels, "--spp", args.spp,
                     "--reps", args.reps, "--images", images_path)
    wave_setup, crate_wave = wave[0], wave[1:]
    images = read_images(images_path)
    lo, hi = setup["bounds_min"], setup["bounds_max"]

    failures = []
    mi_single, mi_wave = [], []
    for variant in args.variants.split(","):
        m = Mitsuba(variant, vol, lo, hi)
        got = m.densities(setup["probe_points"])
        for p, a, b in zip(setup["probe_points"], got, setup["probe_density"]):
            if abs(a - b) > 1e-5 * max(1.0, abs(b)):
                failures.append("%s: density at %s is %g, the crate's %g" % (variant, p, a, b))
        mi_single.append(m.single(setup, args.n, args.reps))
        row, image = m.wave(wave_setup, lo, hi, args.reps)
        mi_wave.append(row)
        images[row["row"]] = image

    # Single ray: every mean against the exact transmittance.
    exact = setup["exact"]
    checked = crate_single + mi_single
    z_single = sidak_z(len(checked))
    for r in checked:
        r["z"] = (r["mean"] - exact) / r["se"]
        if not abs(r["z"]) <= z_single:
            failures.append("single ray, %s: mean %.6g, exact %.6g, z = %.2f (threshold %.2f)"
                            % (r["row"], r["mean"], exact, r["z"], z_single))

    # Wavefront: every image against the exact one, the crate's against Mitsuba's.
    spp, px = wave_setup["spp"], wave_setup["pixels"]
    # The per-pixel variances the tests use: the sample variance, except for an image whose
    # estimates are all 0 or 1 (delta tracking), whose variance under the null hypothesis
    # (mean = the exact T) is T (1 - T). Its sample variance is no standard error where the
    # rare outcome is expected less than once in a block (a nearly clear 16 x 16 block with
    # T = 0.9998 has 0.6 expected zeros in its 4096 estimates: its sample variance is often
    # 0 though T < 1).
    exact_image = images["exact"][0]
    binary = {name for name, (mean, var) in images.items()
              if name != "exact" and is_binary(mean, var, spp)}
    for name in binary:
        images[name] = (images[name][0], [e * (1.0 - e) for e in exact_image])
    pairs = [(name, "exact") for name in images if name != "exact"]
    pairs += [(r["row"], mi_wave[0]["row"]) for r in crate_wave]
    tests = {pair: block_tests(images[pair[0]], images[pair[1]], spp, px, args.block)
             for pair in pairs}
    z_wave = sidak_z(sum(len(t) for t in tests.values()))
    worst = {}
    for (a, b), t in tests.items():
        zs = [abs(z) for z, _ in t if z is not None]
        gaps = [g for z, g in t if z is None]
        worst[(a, b)] = max(zs, default=0.0)
        if worst[(a, b)] > z_wave:
            failures.append("wavefront, %s against %s: block |z| up to %.2f (threshold %.2f)"
                            % (a, b, worst[(a, b)], z_wave))
        if gaps and max(gaps) > 1e-6:
            failures.append("wavefront, %s against %s: zero-variance blocks differ by %g"
                            % (a, b, max(gaps)))

    ray = "origin %s, direction %s, t in [0, %g], exact T = %.4f" % (
        [round(x, 4) for x in setup["origin"]], [round(x, 5) for x in setup["dir"]],
        setup["t_max"], exact)
    print("## One ray (%s), %d estimates a row (the loosened row %d), best of %d, one thread\n"
          % (ray, args.n, max(args.n // 16, 2), args.reps))
    print(table(crate_single + mi_single, mi_single[0]))
    print("\nmeans against the exact T (Sidak z threshold %.2f over %d rows):" % (z_single, len(checked)))
    for r in checked:
        print("  %-55s %.5f +- %.5f  z = %+.2f" % (r["row"], r["mean"], r["se"], r["z"]))
    print("\n## Wavefront: orthographic %d x %d view along +z, %d estimates a pixel, each its own walk,"
          " best of %d, one thread (mean exact T %.4f)\n"
          % (px, px, spp, args.reps, wave_setup["mean_exact"]))
    print(table(crate_wave + mi_wave, mi_wave[0]))
    print("\nblock tests (%d x %d pixel blocks and the whole image; Sidak z threshold %.2f over %d):"
          % (args.block, args.block, z_wave, sum(len(t) for t in tests.values())))
    if binary:
        print("  (variance of the binary images %s taken as T (1 - T) of the exact T)" % sorted(binary))
    for (a, b), z in worst.items():
        print("  %-55s against %-45s max |z| = %.2f" % (a, b, z))
    results = {"single_setup": setup, "single": checked, "wave_setup": wave_setup,
               "wave": crate_wave + mi_wave,
               "block_max_z": {"%s | %s" % k: v for k, v in worst.items()},
               "failures": failures}
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    if failures:
        print("\nFAILED:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("\nall checks hold (results in %s)" % (args.out / "results.json"))


if __name__ == "__main__":
    main()

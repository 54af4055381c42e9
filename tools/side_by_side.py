#!/usr/bin/python3
"""Whole-run throughput of our engine and of LAMMPS on the same dense sheared scene.

    /usr/bin/python3 tools/side_by_side.py [--steps 4000] [--reps 3] [--threads 1] [--install]

1. shear_cell builds and compresses the scene of issue #5 (6400 free spheres of 1.0-1.5 mm plus
   glued rough walls, Hertz E = 1e7 Pa, nu 0.3, e 0.8, mu_p 0.5, Tsuji damping, Mindlin
   tangential, dt 3.6 us, skin 0.2 <d>, sigma = 200 Pa, u_h = 0.5 m/s) and shears it for --steps
   steps; the state at the start of shear (snapshots/state_000000.vtu) is the scene for both.
2. Our engine: `shear_cell --restart` re-runs the shear phase from its checkpoint --reps times;
   the rate is the shear phase's steps/s (its progress line).
3. LAMMPS (`lmp`, Debian's lammps; --install runs apt-get install lammps): the same particles as
   a data file, `pair_style granular` hertz/material + tsuji + mindlin, the bottom wall a rigid
   body free in z under the constant force sigma A, the top wall moving at u_h, the same dt, skin
   and steps, --reps times; the rate from its "Loop time".
4. Agreement check before any ratio: the same N, contacts per free particle within 10%, and
   h and phi (same definition for both, from the final positions) within 2%.
Prints particle-steps/s of each (median of the reps) and the ratio, and writes
side_by_side.json in --out.
"""
import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def read_vtu(path):
    """Arrays of our ASCII VTU snapshot: Points and the named point data."""
    root = ET.parse(path).getroot()
    out = {}
    for da in root.iter("DataArray"):
        name = da.get("Name") or "Points"
        ncomp = int(da.get("NumberOfComponents", "1"))
        v = np.array(da.text.split(), dtype=float)
        out[name] = v.reshape(-1, ncomp) if ncomp > 1 else v
    return out


def scene_measures(xyz, radius, body, contacts, area):
    """h, phi and contacts per free particle, defined the same way for both codes: h between the
    mean centre heights of the two walls' particles, phi = free sphere volume / (A h)."""
    free = body < 0
    h = xyz[body == 1, 2].mean() - xyz[body == 0, 2].mean()
    vol = (4 / 3 * np.pi * radius[free] ** 3).sum()
    return {"h": float(h), "phi": float(vol / (area * h)), "Z": float(contacts[free].mean()),
            "N_free": int(free.sum())}


def run(cmd, env=None, cwd=None):
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"side_by_side: {' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r.stdout + r.stderr


LAMMPS_INPUT = """# written by tools/side_by_side.py: the shear_cell scene at the start of shear
units si
atom_style sphere
atom_modify map array
boundary p p f
newton off
comm_modify vel yes
read_data scene.data
pair_style granular
pair_coeff * * hertz/material {E} {e} {nu} tangential mindlin NULL 1.0 {mu} damping tsuji
neighbor {skin} bin
neigh_modify delay 0 every 1 check yes exclude type 2 2 exclude type 3 3
group free type 1
group bottom type 2
group top type 3
fix integrate free nve/sphere
fix top_wall top move linear {u_h} 0 0
fix load bottom addforce 0 0 {f_atom}
fix bottom_wall bottom rigid single force * off off on torque * off off off
compute contacts free contact/atom
timestep {dt}
thermo 1000
dump final all custom {steps} final.dump id type radius x y z c_contacts
dump_modify final sort id
run {steps}
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dt", type=float, default=3.6e-6)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "side_by_side"))
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    ap.add_argument("--install", action="store_true", help="apt-get install lammps if missing")
    args = ap.parse_args()
    if shutil.which("lmp") is None:
        if not args.install:
            sys.exit("side_by_side: LAMMPS (lmp) not found; rerun with --install (apt, as root)")
        run(["apt-get", "install", "-y", "-q", "--no-install-recommends", "lammps"])
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    ours_dir = os.path.join(args.out, "ours")
    shutil.rmtree(ours_dir, ignore_errors=True)
    p = {"youngs_modulus": 1e7, "restitution": 0.8, "poisson_ratio": 0.3, "friction": 0.5,
         "normal_stress": 200.0, "wall_speed": 0.5, "density": 2650.0}
    d_mean = 1.25e-3
    skin = 0.2 * d_mean
    # Strain for about --steps shear steps at h ~ 59 mm (the exact count is read back).
    strain = args.steps * p["wall_speed"] * args.dt / 0.0595
    sets = [f"{k}={v}" for k, v in p.items()] + [
        "particles=6400", f"dt={args.dt}", f"skin={skin}", f"shear_strain={strain}",
        "transient_strain=0", "plots=false", "checkpoint_strain=100", "snapshot_strain=100",
        "sample_strain=" + str(strain / 4)]
    cmd = [os.path.join(args.build, "drivers", "shear_cell"), "--out", ours_dir]
    for s in sets:
        cmd += ["--set", s]
    print("side_by_side: building and compressing the scene with shear_cell ...", flush=True)
    log = run(cmd, env)
    compression_steps = int(re.search(r"compressed to .* \((\d+) steps\)", log).group(1))
    summary = json.load(open(os.path.join(ours_dir, "summary.json")))
    steps = summary["steps"] - compression_steps
    lx, ly = summary["parameters"]["length_x"], summary["parameters"]["length_y"]

    def our_rate(text):
        return float(re.findall(r"(\d+) steps/s", text)[-1])

    ours = []
    for _ in range(args.reps):
        ours.append(our_rate(run(cmd[:1] + ["--restart", ours_dir], env)))
    final = read_vtu(os.path.join(ours_dir, summary["final"]["snapshot"]))
    ours_scene = scene_measures(final["Points"], final["radius"], final["body"],
                                final["contacts"], lx * ly)

    start = read_vtu(os.path.join(ours_dir, "snapshots", "state_000000.vtu"))
    xyz, radius, body, vel = start["Points"], start["radius"], start["body"], start["velocity"]
    lmp_dir = os.path.join(args.out, "lammps")
    os.makedirs(lmp_dir, exist_ok=True)
    n = len(radius)
    types = np.where(body < 0, 1, np.where(body == 0, 2, 3))
    zlo, zhi = xyz[:, 2].min() - 0.01, xyz[:, 2].max() + 0.01
    with open(os.path.join(lmp_dir, "scene.data"), "w") as f:
        f.write(f"shear_cell scene\n\n{n} atoms\n3 atom types\n\n0 {lx!r} xlo xhi\n"
                f"0 {ly!r} ylo yhi\n{zlo!r} {zhi!r} zlo zhi\n\nAtoms # sphere\n\n")
        for k in range(n):
            x = xyz[k, 0] % lx, xyz[k, 1] % ly, xyz[k, 2]
            f.write(f"{k + 1} {types[k]} {2 * radius[k]!r} {p['density']} {x[0]!r} {x[1]!r} "
                    f"{x[2]!r}\n")
        f.write("\nVelocities\n\n")
        for k in range(n):
            f.write(f"{k + 1} {vel[k, 0]!r} {vel[k, 1]!r} {vel[k, 2]!r} 0 0 0\n")
    f_atom = p["normal_stress"] * lx * ly / int((body == 0).sum())
    with open(os.path.join(lmp_dir, "in.shear"), "w") as f:
        f.write(LAMMPS_INPUT.format(E=p["youngs_modulus"], e=p["restitution"],
                                    nu=p["poisson_ratio"], mu=p["friction"], skin=skin,
                                    u_h=p["wall_speed"], f_atom=f_atom, dt=args.dt, steps=steps))
    theirs = []
    for _ in range(args.reps):
        out = run(["lmp", "-in", "in.shear", "-log", "log.lammps"], env, cwd=lmp_dir)
        m = re.search(r"Loop time of ([\d.eE+-]+) on (\d+) procs.* for (\d+) steps", out)
        theirs.append(int(m.group(3)) / float(m.group(1)))
    last_frame = open(os.path.join(lmp_dir, "final.dump")).read().split("ITEM: ATOMS")[-1]
    dump = np.loadtxt(last_frame.splitlines()[1:])
    lmp_body = np.where(dump[:, 1] == 1, -1, np.where(dump[:, 1] == 2, 0, 1))
    lmp_scene = scene_measures(dump[:, 3:6], dump[:, 2], lmp_body, dump[:, 6], lx * ly)

    agree = (ours_scene["N_free"] == lmp_scene["N_free"]
             and abs(ours_scene["Z"] / lmp_scene["Z"] - 1) < 0.10
             and abs(ours_scene["h"] / lmp_scene["h"] - 1) < 0.02
             and abs(ours_scene["phi"] / lmp_scene["phi"] - 1) < 0.02)
    result = {
        "steps": steps, "dt": args.dt, "threads": args.threads, "particles_total": n,
        "ours_steps_per_s": ours, "lammps_steps_per_s": theirs,
        "ours_particle_steps_per_s": statistics.median(ours) * n,
        "lammps_particle_steps_per_s": statistics.median(theirs) * n,
        "scene": {"ours": ours_scene, "lammps": lmp_scene}, "scenes_agree": agree,
    }
    result["ratio"] = statistics.median(ours) / statistics.median(theirs)
    with open(os.path.join(args.out, "side_by_side.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(f"scene after {steps} steps: ours {ours_scene}, LAMMPS {lmp_scene}")
    if not agree:
        sys.exit("side_by_side: the scenes do not agree; no ratio reported")
    print(f"ours   {statistics.median(ours):8.0f} steps/s = {result['ours_particle_steps_per_s']:.3g}"
          f" particle-steps/s (median of {args.reps})")
    print(f"LAMMPS {statistics.median(theirs):8.0f} steps/s = "
          f"{result['lammps_particle_steps_per_s']:.3g} particle-steps/s (median of {args.reps})")
    print(f"ratio  {result['ratio']:.2f} on {args.threads} thread(s)")


if __name__ == "__main__":
    main()

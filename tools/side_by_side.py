#!/usr/bin/python3
"""Whole-run throughput of our engine, LAMMPS and LIGGGHTS on the same dense sheared scene.

    /usr/bin/python3 tools/side_by_side.py [--steps 4000] [--reps 3] [--threads 1]
                                           [--peers lammps,liggghts] [--install]

1. shear_cell builds and compresses the scene of issue #5 (6400 free spheres of 1.0-1.5 mm plus
   glued rough walls, Hertz E = 1e7 Pa, nu 0.3, e 0.8, mu_p 0.5, Tsuji damping (unclipped, as
   LAMMPS' without limit_damping: our attractive_damping = true), Mindlin
   tangential, dt 3.6 us, skin 0.2 <d>, sigma = 200 Pa, u_h = 0.5 m/s) and shears it for --steps
   steps; the state at the start of shear (snapshots/state_000000.vtu) is the scene for both.
2. Our engine: `shear_cell --from` runs the shear phase from the compressed state --reps times;
   the rate is the shear phase's steps/s (its progress line).
3. Each peer (--install runs apt-get install for the missing ones) gets the same particles as a
   data file, the bottom wall a rigid body free in z under the constant force sigma A, the top
   wall moving at u_h, the same dt, skin and steps, --reps times; the rate from its "Loop time".
   With --threads N > 1 each peer runs on N MPI ranks (`mpirun -np N`, Debian's Open MPI, which
   both packages are built with; neither has an OpenMP pair style here), so every code uses the
   same N cores; on 1 thread the peers run without mpirun.
   LAMMPS (`lmp`, Debian's lammps): `pair_style granular` hertz/material + tsuji + mindlin.
   LIGGGHTS (`liggghts`, Debian's liggghts 3.8): `pair_style gran model hertz tangential
   history`, its own restitution-based Hertz damping and history tangential spring (the closest
   it has to the same contact law; the agreement check below says whether that is close enough).
4. Agreement check before any ratio: the same N, contacts per free particle within 10%, and
   h and phi (same definition for all, from the final positions) within 2%.
The repetitions run in rounds, every code once per round, so a slow spell of a shared host slows
all codes alike; the ratio to each peer is the median of the rounds' ratios.
Prints particle-steps/s of each (median of the reps) and our ratio to each peer, and writes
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


# The walls, the integration and the output: the same commands in both peers.
SHARED_TAIL = """group free type 1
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
""" + SHARED_TAIL

LIGGGHTS_INPUT = """# written by tools/side_by_side.py: the shear_cell scene at the start of shear
atom_style granular
atom_modify map array
boundary p p f
newton off
communicate single vel yes
units si
read_data scene.data
neighbor {skin} bin
neigh_modify delay 0 every 1 check yes exclude type 2 2 exclude type 3 3
fix m1 all property/global youngsModulus peratomtype {E} {E} {E}
fix m2 all property/global poissonsRatio peratomtype {nu} {nu} {nu}
fix m3 all property/global coefficientRestitution peratomtypepair 3 {e9}
fix m4 all property/global coefficientFriction peratomtypepair 3 {mu9}
pair_style gran model hertz tangential history
pair_coeff * *
""" + SHARED_TAIL

# name: (executable, Debian package, input template, the data file's Atoms header)
PEERS = {
    "lammps": ("lmp", "lammps", LAMMPS_INPUT, "Atoms # sphere"),
    "liggghts": ("liggghts", "liggghts", LIGGGHTS_INPUT, "Atoms"),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--dt", type=float, default=3.6e-6)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "side_by_side"))
    ap.add_argument("--build", default=os.path.join(ROOT, "build", "release"))
    ap.add_argument("--peers", default="lammps,liggghts",
                    help="comma-separated peers to compare with: " + ", ".join(PEERS))
    ap.add_argument("--install", action="store_true", help="apt-get install missing peers")
    args = ap.parse_args()
    if args.threads < 1:
        sys.exit(f"side_by_side: --threads {args.threads}: must be at least 1")
    peers = [q for q in args.peers.split(",") if q]
    for q in peers:
        if q not in PEERS:
            sys.exit(f"side_by_side: --peers {q}: unknown; allowed: {', '.join(PEERS)}")
        exe, package = PEERS[q][:2]
        if shutil.which(exe) is None:
            if not args.install:
                sys.exit(f"side_by_side: {q} ({exe}) not found; rerun with --install (apt, as root)")
            run(["apt-get", "install", "-y", "-q", "--no-install-recommends", package])
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads))
    # The peers on as many cores as our threads: MPI ranks (Open MPI refuses root unless told).
    launch, peer_env = [], dict(env, OMP_NUM_THREADS="1")  # a peer's threads are its ranks
    if args.threads > 1:
        if shutil.which("mpirun") is None:
            sys.exit("side_by_side: --threads > 1 runs the peers under mpirun, which is not found "
                     "(Debian's openmpi-bin comes with lammps and liggghts)")
        launch = ["mpirun", "-np", str(args.threads)]
        peer_env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    prep_dir = os.path.join(args.out, "prepared")
    shutil.rmtree(prep_dir, ignore_errors=True)
    p = {"youngs_modulus": 1e7, "restitution": 0.8, "poisson_ratio": 0.3, "friction": 0.5,
         "normal_stress": 200.0, "wall_speed": 0.5, "density": 2650.0}
    d_mean = 1.25e-3
    skin = 0.2 * d_mean
    # Strain for about --steps shear steps at h ~ 59 mm (the exact count is read back).
    strain = args.steps * p["wall_speed"] * args.dt / 0.0595
    sets = [f"{k}={v}" for k, v in p.items()] + [
        "particles=6400", f"dt={args.dt}", f"skin={skin}", "attractive_damping=true",
        "shear_strain=1e-9",
        "transient_strain=0", "plots=false", "checkpoint_strain=100", "snapshot_strain=100"]
    ours_exe = os.path.join(args.build, "drivers", "shear_cell")
    cmd = [ours_exe, "--out", prep_dir]
    for s in sets:
        cmd += ["--set", s]
    print("side_by_side: building and compressing the scene with shear_cell ...", flush=True)
    run(cmd, env)
    # A first shear run from the compressed state (shear_cell --from) gives the step count and the
    # scene the peers start from; the timed repetitions follow, interleaved with the peers'.
    def run_ours(k):
        ours_dir = os.path.join(args.out, f"ours_{k}")
        shutil.rmtree(ours_dir, ignore_errors=True)
        log = run([ours_exe, "--from", prep_dir, "--out", ours_dir, "--set", f"shear_strain={strain}",
                   "--set", f"sample_strain={strain / 4}"], env)
        return ours_dir, log, float(re.findall(r"(\d+) steps/s", log)[-1])

    ours_dir0, log, _ = run_ours(0)
    first_step = int(re.search(r"new run from the state at step (\d+)", log).group(1))
    summary = json.load(open(os.path.join(ours_dir0, "summary.json")))
    steps = summary["steps"] - first_step
    lx, ly = summary["parameters"]["length_x"], summary["parameters"]["length_y"]
    final = read_vtu(os.path.join(ours_dir0, summary["final"]["snapshot"]))
    scenes = {"ours": scene_measures(final["Points"], final["radius"], final["body"],
                                     final["contacts"], lx * ly)}
    rates = {"ours": []}

    start = read_vtu(os.path.join(ours_dir0, "snapshots", "state_000000.vtu"))
    xyz, radius, body, vel = start["Points"], start["radius"], start["body"], start["velocity"]
    n = len(radius)
    types = np.where(body < 0, 1, np.where(body == 0, 2, 3))
    zlo, zhi = xyz[:, 2].min() - 0.01, xyz[:, 2].max() + 0.01
    f_atom = p["normal_stress"] * lx * ly / int((body == 0).sum())
    for q in peers:
        template, atoms_header = PEERS[q][2:]
        peer_dir = os.path.join(args.out, q)
        os.makedirs(peer_dir, exist_ok=True)
        with open(os.path.join(peer_dir, "scene.data"), "w") as f:
            f.write(f"shear_cell scene\n\n{n} atoms\n3 atom types\n\n0 {lx!r} xlo xhi\n"
                    f"0 {ly!r} ylo yhi\n{zlo!r} {zhi!r} zlo zhi\n\n{atoms_header}\n\n")
            for k in range(n):
                x = xyz[k, 0] % lx, xyz[k, 1] % ly, xyz[k, 2]
                f.write(f"{k + 1} {types[k]} {2 * radius[k]!r} {p['density']} {x[0]!r} {x[1]!r} "
                        f"{x[2]!r}\n")
            f.write("\nVelocities\n\n")
            for k in range(n):
                f.write(f"{k + 1} {vel[k, 0]!r} {vel[k, 1]!r} {vel[k, 2]!r} 0 0 0\n")
        with open(os.path.join(peer_dir, "in.shear"), "w") as f:
            f.write(template.format(E=p["youngs_modulus"], e=p["restitution"],
                                    nu=p["poisson_ratio"], mu=p["friction"], skin=skin,
                                    e9=" ".join([str(p["restitution"])] * 9),
                                    mu9=" ".join([str(p["friction"])] * 9),
                                    u_h=p["wall_speed"], f_atom=f_atom, dt=args.dt, steps=steps))
        rates[q] = []

    # The repetitions in rounds, each code once per round in turn: a slow spell of a shared host
    # then slows every code alike instead of whichever ran during it. The ratio is reported as
    # the median of the per-round ratios, beside the median rates.
    for k in range(args.reps):
        rates["ours"].append(run_ours(k)[2])
        for q in peers:
            peer_dir = os.path.join(args.out, q)
            out = run(launch + [PEERS[q][0], "-in", "in.shear", "-log", "log." + q], peer_env,
                      cwd=peer_dir)
            m = re.search(r"Loop time of ([\d.eE+-]+) on (\d+) procs.* for (\d+) steps", out)
            if m is None:
                sys.exit(f"side_by_side: {q} printed no 'Loop time ... on P procs for S steps' "
                         f"line (its log: {os.path.join(peer_dir, 'log.' + q)})")
            if int(m.group(2)) != args.threads:
                sys.exit(f"side_by_side: {q} ran on {m.group(2)} procs, not {args.threads}")
            rates[q].append(int(m.group(3)) / float(m.group(1)))
    for q in peers:
        peer_dir = os.path.join(args.out, q)
        last_frame = open(os.path.join(peer_dir, "final.dump")).read().split("ITEM: ATOMS")[-1]
        dump = np.loadtxt(last_frame.splitlines()[1:])
        peer_body = np.where(dump[:, 1] == 1, -1, np.where(dump[:, 1] == 2, 0, 1))
        scenes[q] = scene_measures(dump[:, 3:6], dump[:, 2], peer_body, dump[:, 6], lx * ly)

    o = scenes["ours"]
    agree = {q: (o["N_free"] == scenes[q]["N_free"] and abs(o["Z"] / scenes[q]["Z"] - 1) < 0.10
                 and abs(o["h"] / scenes[q]["h"] - 1) < 0.02
                 and abs(o["phi"] / scenes[q]["phi"] - 1) < 0.02) for q in peers}
    median = {k: statistics.median(v) for k, v in rates.items()}
    result = {
        "steps": steps, "dt": args.dt, "threads": args.threads, "particles_total": n,
        "steps_per_s": rates, "particle_steps_per_s": {k: v * n for k, v in median.items()},
        "scene": scenes, "scenes_agree": agree,
        "ratio": {q: statistics.median(a / b for a, b in zip(rates["ours"], rates[q]))
                  for q in peers if agree[q]},
    }
    with open(os.path.join(args.out, "side_by_side.json"), "w") as f:
        json.dump(result, f, indent=2)
    for k in rates:
        print(f"{k:9s} {median[k]:8.0f} steps/s = {median[k] * n:.3g} particle-steps/s "
              f"(median of {args.reps}); scene after {steps} steps: {scenes[k]}")
    for q in peers:
        if agree[q]:
            print(f"ratio ours/{q}: {result['ratio'][q]:.2f} on {args.threads} core(s) (median "
                  f"of {args.reps} rounds' ratios)")
        else:
            print(f"side_by_side: the scenes of ours and {q} do not agree; no ratio reported")
    if not all(agree.values()):
        sys.exit(1)


if __name__ == "__main__":
    main()

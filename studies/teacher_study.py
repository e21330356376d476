"""Study (not a test): TSPulse vs PCA Teachers against fault-free twins.

Fits each Teacher on nominal training recordings, then scores (a) held-out nominal
recordings with the augmentation's injected anomalies and (b) faulty recordings and
their fault-free twins, and prints VUS-PR (TSB-AD 1.5 definition,
``faultbed.detector.evaluation.vus``)
beside the twin's and a constant score's, plus fit time and scoring throughput.

Data: recordings simulated by ``scenarios`` when ``--sim`` is given and the simulator
works; otherwise synthetic robot-like channels (``synthetic_mission`` below: drive
commands, wheel speeds/currents/voltages/temperatures, a battery, IMU and GNSS),
with three physical fault types on a twin pair: power drain (extra battery current,
a level shift), overload (more current in every wheel for the same motion) and GNSS
jamming (noisier GNSS, lower C/N0).

Run: ``nice .venv/bin/python studies/teacher_study.py [--budget 240] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from faultbed.detector.evaluation.vus import vus_pr
from faultbed.models.augment import augment
from faultbed.models.teacher import make_teacher

RATE = 50.0


def synthetic_mission(
    seed: int, n: int = 9000, fault: str | None = None, start: int = 4000, length: int = 2500
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Synthetic robot-like (n, C) channels; ``fault`` acts on [start, start+length).

    The random draws never depend on ``fault``, so ``fault=None`` with the same seed is
    the twin, identical up to ``start``.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    # Commanded speed: piecewise constant legs with ramps, and pauses (pedestrians).
    legs = np.cumsum(rng.integers(200, 800, size=n // 200 + 2))
    v_cmd = np.zeros(n)
    w_cmd = np.zeros(n)
    prev = 0
    for end in legs:
        a, b = prev, min(end, n)
        if a >= n:
            break
        v_cmd[a:b] = rng.choice([0.0, 0.5, 0.8, 1.0, 1.2], p=[0.1, 0.2, 0.3, 0.3, 0.1])
        w_cmd[a:b] = rng.normal(0, 0.3) if rng.random() < 0.5 else 0.0
        prev = end
    kernel = np.ones(50) / 50
    v = np.convolve(v_cmd, kernel, mode="same")
    w = np.convolve(w_cmd, kernel, mode="same")
    acc = np.gradient(v) * RATE
    terrain = np.convolve(rng.normal(size=n), np.ones(100) / 10, mode="same")
    load = np.zeros(n)
    extra_batt = np.zeros(n)
    gnss_noise = np.ones(n)
    if fault is not None:
        seg = slice(start, start + length)
        if fault == "power_drain":
            extra_batt[seg] = 2.5
        elif fault == "overload":
            load[seg] = 0.6
        elif fault == "gnss_jamming":
            gnss_noise[seg] = 6.0
        else:
            raise ValueError(fault)
    chans: dict[str, np.ndarray] = {"cmd.v": v_cmd, "cmd.w": w_cmd}
    r_wheel, half_track = 0.1, 0.25
    currents = []
    volts = []
    batt_v = 25.0 - 0.0002 * np.arange(n) * (1 + 0.1 * rng.random())
    for wheel in ("fl", "fr", "rl", "rr"):
        side = -1 if wheel in ("fl", "rl") else 1
        speed = (v + side * w * half_track) / r_wheel
        torque = 0.8 * acc + 0.5 * (1 + load) * np.sign(speed) * (np.abs(v) > 0.05)
        torque = torque + 0.3 * terrain + 0.05 * rng.normal(size=n)
        current = 2.0 * torque * (1 + load) + 0.1 * rng.normal(size=n)
        volt = 0.9 * speed + 0.6 * current + 0.05 * rng.normal(size=n)
        temp = 25 + np.cumsum(0.0004 * current**2 - 0.0001 * (np.arange(n) > 0)) * 0.5
        chans[f"wheel.{wheel}.speed"] = speed + 0.05 * rng.normal(size=n)
        chans[f"wheel.{wheel}.current"] = current
        chans[f"wheel.{wheel}.voltage"] = volt
        chans[f"wheel.{wheel}.torque"] = torque
        chans[f"wheel.{wheel}.temp"] = temp + 0.05 * rng.normal(size=n)
        currents.append(current)
        volts.append(volt)
    i_batt = np.sum(np.abs(currents), axis=0) * 0.5 + 0.8 + extra_batt + 0.05 * rng.normal(size=n)
    soc = 0.9 - np.cumsum(i_batt) / (RATE * 3600 * 20)
    vb = batt_v - 0.05 * i_batt + 0.02 * rng.normal(size=n)
    chans["battery.voltage"] = vb
    chans["battery.current"] = i_batt
    chans["battery.soc"] = soc
    chans["battery.power"] = vb * i_batt
    chans["battery.temp"] = 22 + np.cumsum(0.00002 * i_batt**2) + 0.02 * rng.normal(size=n)
    chans["imu.accel.x"] = acc + 0.3 * terrain + 0.1 * rng.normal(size=n)
    chans["imu.accel.y"] = v * w + 0.1 * rng.normal(size=n)
    chans["imu.accel.z"] = 9.81 + 0.5 * terrain + 0.1 * rng.normal(size=n)
    chans["imu.gyro.x"] = 0.05 * terrain + 0.01 * rng.normal(size=n)
    chans["imu.gyro.y"] = 0.05 * np.roll(terrain, 7) + 0.01 * rng.normal(size=n)
    chans["imu.gyro.z"] = w + 0.01 * rng.normal(size=n)
    yaw = np.cumsum(w) / RATE
    chans["imu.orient.roll"] = 0.02 * terrain + 0.002 * rng.normal(size=n)
    chans["imu.orient.pitch"] = 0.02 * np.roll(terrain, 13) + 0.002 * rng.normal(size=n)
    chans["imu.orient.yaw"] = np.angle(np.exp(1j * yaw))
    east = np.cumsum(v * np.cos(yaw)) / RATE
    north = np.cumsum(v * np.sin(yaw)) / RATE
    gn = 0.3 * gnss_noise
    chans["gnss.east"] = east + gn * rng.normal(size=n)
    chans["gnss.north"] = north + gn * rng.normal(size=n)
    chans["gnss.up"] = 0.5 * gn * rng.normal(size=n)
    chans["gnss.speed"] = np.abs(v) + 0.1 * gnss_noise * rng.normal(size=n)
    chans["gnss.course"] = np.angle(np.exp(1j * yaw)) + 0.05 * gnss_noise * rng.normal(size=n)
    chans["gnss.fix"] = np.full(n, 3.0)
    chans["gnss.sats"] = np.round(12 + 2 * np.sin(t / 60) - (gnss_noise > 1) * 4)
    chans["gnss.hdop"] = 0.8 + 0.1 * rng.random(n) + (gnss_noise - 1) * 0.4
    chans["gnss.cn0"] = 42 + rng.normal(size=n) - (gnss_noise - 1) * 2.5
    chans["odom.v"] = v + 0.02 * rng.normal(size=n)
    chans["odom.w"] = w + 0.02 * rng.normal(size=n)
    names = list(chans)
    label = np.zeros(n, dtype=np.int8)
    if fault is not None:
        label[start : start + length] = 1
    return np.stack([chans[c] for c in names], axis=1), label, names


def evaluate(teacher, held, pairs) -> dict:
    """VUS-PR on injected anomalies and on faulty/twin pairs, with throughput."""
    res: dict = {}
    inj_scores, inj_labels = [], []
    t0 = time.perf_counter()
    cells = 0
    for i, x in enumerate(held):
        for a in augment(x, 2, seed=1000 + i):
            inj_scores.append(teacher.score(a.data))
            inj_labels.append(a.label())
            cells += a.data.size
    s = np.concatenate(inj_scores)
    lab = np.concatenate(inj_labels)
    res["injected"] = {
        "vus_pr": vus_pr(lab, s, window=100),
        "constant": vus_pr(lab, np.zeros_like(s), window=100),
    }
    for name, (xf, xt, lab) in pairs.items():
        sf, st = teacher.score(xf), teacher.score(xt)
        cells += xf.size + xt.size
        res[name] = {
            "vus_pr": vus_pr(lab, sf, window=100),
            "twin": vus_pr(lab, st, window=100),
            "constant": vus_pr(lab, np.zeros_like(sf), window=100),
        }
    dt = time.perf_counter() - t0
    res["scoring_channel_steps_per_s"] = cells / dt
    return res


def cost(budget: float, kind: str = "tspulse") -> dict:
    """The default preset's Teacher work: fit on 4 x 9,000 steps, score those and 6
    augmented copies of each; wall time and throughput."""
    train = [synthetic_mission(s, 9000)[0] for s in range(4)]
    names = synthetic_mission(0, 100)[2]
    t0 = time.perf_counter()
    teacher = make_teacher(kind, names)
    teacher.fit(train, seed=0, time_budget_s=budget)
    fit_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    cells = computed = model_s = 0.0
    for i, x in enumerate(train):
        for data in [x] + [a.data for a in augment(x, 6, seed=i)]:
            teacher.score(data)
            cells += data.size
            st = teacher.last_score_stats
            computed += st.get("computed_channel_steps", data.size)
            model_s += st.get("model_seconds", st.get("seconds", 0.0))
    score_s = time.perf_counter() - t1
    return {
        "channels": len(names),
        "fit_seconds": fit_s,
        "score_seconds": score_s,
        "total_seconds": fit_s + score_s,
        "channel_steps_scored": cells,
        "effective_channel_steps_per_s": cells / score_s,
        "model_channel_steps_per_s": computed / max(model_s, 1e-9),
        "fit": getattr(teacher, "fit_summary", {}),
    }


def load_simulated(root: str) -> tuple[list, list, dict, list[str]]:
    """Recordings written by ``faultbed generate`` under ``root``: ``train/`` and
    ``held/`` (nominal), ``test/`` (faulty missions and their ``_twin`` files)."""
    from pathlib import Path

    from faultbed.scenarios.recording import Recording

    base = Path(root)

    def read(d: str) -> list:
        return [Recording.read(p) for p in sorted((base / d).glob("*.parquet"))]

    train, held = read("train"), read("held")
    names = list(train[0].channels)
    pairs = {}
    for p in sorted((base / "test").glob("*.parquet")):
        if p.stem.endswith("_twin"):
            continue
        twin = p.with_name(p.stem + "_twin.parquet")
        rf, rt = Recording.read(p), Recording.read(twin)
        pairs[p.stem] = (rf.data, rt.data, rf.label)
    return [r.data for r in train], [r.data for r in held], pairs, names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=240.0, help="TSPulse training budget (s)")
    ap.add_argument("--quick", action="store_true", help="small data, short budget")
    ap.add_argument("--teachers", default="pca,tspulse,tspulse-revin", help="comma list")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--cost", action="store_true", help="time the default preset's Teacher work")
    ap.add_argument("--sim", default=None, help="simulated recordings folder (load_simulated)")
    args = ap.parse_args()
    if args.cost:
        r = cost(args.budget)
        r["fit"].pop("val_history", None)
        print(json.dumps(r, indent=1, default=float))
        return
    n = 3000 if args.quick else 9000
    if args.sim:
        train, held, pairs, names = load_simulated(args.sim)
    else:
        train = [synthetic_mission(s, n)[0] for s in range(4)]
        names = synthetic_mission(0, 100)[2]
        held = [synthetic_mission(s, n)[0] for s in (20, 21)]
        pairs = {}
        for k, fault in enumerate(("power_drain", "overload", "gnss_jamming")):
            start, length = (n * 4) // 9, n // 4
            xf, lab, _ = synthetic_mission(40 + k, n, fault, start, length)
            xt, _, _ = synthetic_mission(40 + k, n, None, start, length)
            pairs[fault] = (xf, xt, lab)
    results = {}
    for spec in args.teachers.split(","):
        cfg: dict = {}
        kind = spec
        if spec == "tspulse-revin":
            kind, cfg = "tspulse", {"revin": True}
        elif spec == "pca-mean":
            kind, cfg = "pca", {"reduce": "mean"}
        elif spec == "tspulse-mean":
            kind, cfg = "tspulse", {"reduce": "mean"}
        elif spec == "tspulse-mix":
            kind, cfg = "tspulse", {"mode": "mix_channel"}
        elif spec == "ensemble":
            kind, cfg = "ensemble", {}
        teacher = make_teacher(kind, names, **cfg)
        t0 = time.perf_counter()
        budget = 20.0 if args.quick else args.budget
        teacher.fit(train, seed=0, time_budget_s=budget, progress=False)
        fit_s = time.perf_counter() - t0
        r = evaluate(teacher, held, pairs)
        r["fit_seconds"] = fit_s
        r["fit"] = getattr(teacher, "fit_summary", {})
        r["fit"].pop("val_history", None)
        results[spec] = r
        print(spec, json.dumps(r, indent=1, default=float), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1, default=float)


if __name__ == "__main__":
    main()

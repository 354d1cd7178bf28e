#!/usr/bin/env python3
"""What the backbone map lets any identifier reach: linear (ridge) probes per unlabeled class.

Diagnostic only (issue 28): it reads val frames' labels to fit probes, so nothing it prints
may choose a setting. Three ceilings, AP pooled over classes (each class's scores standardised)
beside the base rate of positives, and per class:
  supervised  -- unknown classes, probe fitted on the TRAINING scenes' states (plenty of real
                 examples), measured on val: what a trained detector gets from this map;
  few-shot    -- unknown and unseen, probe fitted on the OTHER val scenes holding the class
                 (leave one scene out): what a handful of real examples give;
  template    -- unknown and unseen, the generated map's object cells (centre minus border,
                 mean of the K images) matched by cosine to each cell, max over cells: what
                 the TFG's images give without training.
Usage: PYTHONPATH=build/python python3 scripts/uoi_ceiling.py WORLD [features|fine ...]
"""
import sys
import h5py
import numpy as np
import zsnav


def ap(scores, labels):
    o = np.argsort(-scores, kind="stable")
    l = labels[o]
    h = np.cumsum(l)
    return float((h[l == 1] / (np.nonzero(l)[0] + 1)).sum() / max(1, l.sum()))


def load(world, scenes, key):
    xs, vis, present = [], [], []
    for s in scenes:
        xs.append(h5py.File(f"{world}/features/{s}.h5", "r")[key][:])
        g = h5py.File(f"{world}/graph/{s}.h5", "r")
        ic, vo, vi = g["instance_class"][:], g["visible_offsets"][:], g["visible_instances"][:]
        vis.append([set(ic[vi[vo[i]:vo[i + 1]]].tolist()) for i in range(len(vo) - 1)])
        present.append(set(ic[1:].tolist()))
    return xs, vis, present


def report(name, kind, rows):
    if not rows:
        return
    s = np.concatenate([(c - c.mean()) / (c.std() + 1e-9) for _, c, _ in rows])
    l = np.concatenate([y for _, _, y in rows])
    per = " ".join(f"{cls}:{ap(c, y):.2f}" for cls, c, y in rows)
    print(f"{name:10s} {kind:8s} pooled AP {ap(s, l):.3f}  base {l.mean():.3f}  per class {per}", flush=True)


def main():
    world = sys.argv[1]
    keys = sys.argv[2:] or ["features", "fine"]
    w = zsnav.World(world)
    g = h5py.File(f"{world}/tfg_images.h5", "r")
    classes, kinds, gen = g["classes"][:], g["kinds"][:], g["maps"][:]
    C, side = int(g.attrs["channels"]), int(g.attrs["map_side"])
    kind_name = {1: "unknown", 2: "unseen"}
    for key in keys:
        xt, vt, pt = load(world, w.scenes("train"), key)
        xv, vv, pv = load(world, w.scenes("val"), key)
        a = np.concatenate(xt)
        mu, sd = a.mean(0), a.std(0) + 1e-6
        a = (a - mu) / sd
        zv = [(x - mu) / sd for x in xv]
        lab = lambda V, cls: np.array([cls in v for v in V], dtype=np.uint8)
        # supervised: one ridge solve for every unknown class
        ms = [m for m in range(len(classes)) if kinds[m] == 1]
        y = np.stack([np.concatenate([lab(V, classes[m]) for V in vt]).astype(float) for m in ms], 1)
        y = (y - y.mean(0)) / (y.std(0) + 1e-9)
        wm = np.linalg.solve(a.T @ a + 0.05 * len(a) * np.eye(a.shape[1]), a.T @ y)
        rows = []
        for j, m in enumerate(ms):
            idx = [i for i in range(len(zv)) if classes[m] in pv[i]]
            if idx:
                rows.append((int(classes[m]), np.concatenate([zv[i] @ wm[:, j] for i in idx]),
                             np.concatenate([lab(vv[i], classes[m]) for i in idx])))
        print(f"[{key}: {a.shape[1]} values per state, {len(a)} training states, {sum(map(len, zv))} val states]")
        report("supervised", "unknown", rows)
        for kind in (1, 2):
            rows = []
            for m in range(len(classes)):
                if kinds[m] != kind:
                    continue
                cls = classes[m]
                sc_all, lab_all = [], []
                for i in range(len(zv)):
                    others = [j for j in range(len(zv)) if j != i and cls in pv[j]]
                    if cls not in pv[i] or not others:
                        continue
                    x = np.concatenate([zv[j] for j in others])
                    t = np.concatenate([lab(vv[j], cls) for j in others]).astype(float)
                    if t.sum() == 0:
                        continue
                    wt = np.where(t == 1, 0.5 / t.mean(), 0.5 / (1 - t.mean()))
                    xw, tw = x * np.sqrt(wt)[:, None], (2 * t - 1) * np.sqrt(wt)
                    alpha = np.linalg.solve(xw @ xw.T + 0.05 * x.shape[1] * np.eye(len(x)), tw)  # dual form
                    sc_all.append(zv[i] @ (xw.T @ alpha))
                    lab_all.append(lab(vv[i], cls))
                if sc_all:
                    rows.append((int(cls), np.concatenate(sc_all), np.concatenate(lab_all)))
            report("few-shot", kind_name[kind], rows)
    # the TFG's own maps as templates (coarse map only: the generated maps are of the coarse backbone)
    xv, vv, pv = load(world, w.scenes("val"), "features")
    cells = side * side
    cellrows = lambda x: np.swapaxes(x.reshape(x.shape[:-1] + (C, cells)), -1, -2)
    cr = np.concatenate([cellrows(x) for x in xv]).reshape(-1, C)
    mu, sd = cr.mean(0), cr.std(0) + 1e-6
    lo, hi = side // 2 - 1, side // 2
    centre = [r * side + c for r in range(side) for c in range(side) if lo <= r <= hi and lo <= c <= hi]
    border = [r * side + c for r in range(side) for c in range(side) if r in (0, side - 1) or c in (0, side - 1)]
    for kind in (1, 2):
        rows = []
        for m in range(len(classes)):
            if kinds[m] != kind:
                continue
            gm = cellrows(gen[m])
            t = (gm[:, centre].mean(1) - gm[:, border].mean(1)).mean(0) / sd
            t /= np.linalg.norm(t) + 1e-9
            sc, ls = [], []
            for x, V, P in zip(xv, vv, pv):
                if classes[m] in P:
                    z = (cellrows(x) - mu) / sd
                    sc.append(((z @ t) / (np.linalg.norm(z, axis=2) + 1e-9)).max(1))
                    ls.append(lab(V, classes[m]))
            if sc:
                rows.append((int(classes[m]), np.concatenate(sc), np.concatenate(ls)))
        report("template", kind_name[kind], rows)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reads the perception files of a `zsnav export ai2thor` folder the way the
VTNet and ORG/HOZ code lines do (h5py, a dataset per state key) and checks
their documented layouts against the world's object buffers.

usage: check_perception_export.py EXPORT_DIR WORLD_DIR
Exit 0 when every check holds; prints one line per scene and "N failures".
"""
import json
import os
import sys

import h5py
import numpy as np


def main(export_dir, world_dir):
    failures = 0
    total_rows = 0
    scenes = sorted(d for d in os.listdir(export_dir) if os.path.isdir(os.path.join(export_dir, d)))
    for scene in scenes:
        d = os.path.join(export_dir, scene)
        vt = [f for f in os.listdir(d) if f.startswith("detr_features_") and f.endswith("cls.hdf5")]
        hz = [f for f in os.listdir(d) if f.startswith("det_feature_") and f.endswith("_cates.hdf5")]
        if len(vt) != 1 or len(hz) != 1:
            print(scene, "missing detr_features_*cls.hdf5 or det_feature_*_cates.hdf5")
            failures += 1
            continue
        b = h5py.File(os.path.join(world_dir, "buffers", scene + ".h5"), "r")
        K, dim = int(b.attrs["classes"]), int(b.attrs["dim"])
        off, cls, score, box = b["offsets"][:], b["cls"][:], b["score"][:], b["box"][:]
        feat, app = b["feature"][:], b["appearance"][:]
        V, H = h5py.File(os.path.join(d, vt[0]), "r"), h5py.File(os.path.join(d, hz[0]), "r")
        pose = b["pose"][:]
        keys = ["%.2f|%.2f|%d|%d" % (round(p[0], 2) + 0.0, round(p[1], 2) + 0.0, int(p[2]), int(p[3])) for p in pose]
        if set(keys) != set(V.keys()) or set(keys) != set(H.keys()):
            print(scene, "state keys differ from the buffers' poses")
            failures += 1
            continue
        bad = 0
        for s, k in enumerate(keys):
            v, h = V[k][:], H[k][:]
            if v.shape[1] != 264 or h.shape != (K, 517) or v.dtype != np.float32:
                bad += 1
                continue
            rows = range(off[s], off[s + 1])
            # VTNet: a row per detection, label 1..K, score, box/300 in [0, 1]; the rest zero.
            if np.any(v[len(rows):] != 0):
                bad += 1
            for r, n in enumerate(rows):
                c = cls[n]
                ok = int(v[r, 257]) == c + 1 and abs(v[r, 256] - score[n]) < 1e-6
                ok &= np.allclose(v[r, 260:264] / 300.0, box[n], atol=1e-6)
                ok &= np.allclose(v[r, :min(dim, 256)], feat[n, :256], atol=1e-3)
                # ORG/HOZ: the class's row holds the pooled appearance, box and score.
                ok &= abs(h[c, 516] - score[n]) < 1e-6 and np.allclose(h[c, 512:516] / 300.0, box[n], atol=1e-6)
                ok &= np.allclose(h[c, :min(app.shape[1], 512)], app[n, :512], atol=1e-3)
                bad += not ok
            absent = set(range(K)) - set(cls[off[s]:off[s + 1]].tolist())
            bad += sum(1 for c in absent if np.any(h[c] != 0))
        print("%s: %d states, %d buffer rows, %d bad" % (scene, len(keys), off[-1], bad))
        failures += bad
        total_rows += int(off[-1])
    if total_rows == 0:  # the row checks above would have checked nothing
        print("no buffer rows in any scene")
        failures += 1
    print("%d failures" % failures)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))

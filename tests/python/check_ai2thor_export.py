#!/usr/bin/env python3
"""Reads a `zsnav export ai2thor` folder the way the SAVN line's Python code
does (json + networkx + h5py) and checks it against the zsnav world it came
from.

usage: check_ai2thor_export.py EXPORT_DIR WORLD_DIR
Exit 0 when every check holds; prints one line per scene.
"""
import json
import os
import sys

import h5py
import networkx as nx
from networkx.readwrite import json_graph

DI = [0, 1, 1, 1, 0, -1, -1, -1]  # MoveAhead per heading (45 deg steps): 0 -> +z, 90 -> +x
DJ = [1, 1, 0, -1, -1, -1, 0, 1]


def key(x, z, r, h):
    return "%.2f|%.2f|%d|%d" % (round(x, 2) + 0.0, round(z, 2) + 0.0, r, h)


def next_key(k, action):
    """The offline controller's guessed next state (allenai/savn get_next_state)."""
    x, z, r, h = k.split("|")
    x, z, r, h = float(x), float(z), int(r), int(h)
    if action == 0:
        x, z = x + 0.25 * DI[r // 45], z + 0.25 * DJ[r // 45]
    elif action == 1:
        r = (r - 45) % 360
    elif action == 2:
        r = (r + 45) % 360
    elif action == 3:
        h -= 30
    elif action == 4:
        h += 30
    return key(x, z, r, h)


def load_graph(path):
    data = json.load(open(path))
    try:  # networkx >= 3.4 names the key; older versions read "links"
        g = json_graph.node_link_graph(data, edges="links")
    except TypeError:
        g = json_graph.node_link_graph(data)
    return g.to_directed()


def main(export_dir, world_dir):
    failures = 0
    ep = h5py.File(os.path.join(world_dir, "episodes.h5"), "r")
    scenes = json.loads(ep.attrs["scenes"])
    lstar = {}  # (scene, start key, target class id) -> L*
    catalog_names = {}
    for split in ("val", "test"):
        for row in ep[split][:]:
            scene = scenes[row[0]]
            g = h5py.File(os.path.join(world_dir, "graph", scene + ".h5"), "r")
            grid, st = g["grid"][:], g["states"][row[1]]
            k = key(grid[2] + st[0] * grid[4], grid[3] + st[1] * grid[4], int(st[2]) * 45, int(st[3]) * 30)
            lstar[(scene, k, int(row[2]))] = int(row[4])
    for scene in sorted(os.listdir(export_dir)):
        d = os.path.join(export_dir, scene)
        G = load_graph(os.path.join(d, "graph.json"))
        vis = json.load(open(os.path.join(d, "visible_object_map.json")))
        opt = json.load(open(os.path.join(d, "optimal_action.json")))
        prov = json.load(open(os.path.join(d, "zsnav_provenance.json")))
        assert prov["scene"] == scene
        R = G.reverse(copy=True)
        types = sorted({t for row in opt.values() for t in row})
        checked = 0
        for t in types:
            goals = {s for oid, states in vis.items() if oid.split("|")[0] == t for s in states}
            dist = nx.multi_source_dijkstra_path_length(R, goals) if goals else {}
            for s, row in opt.items():
                if t not in row:
                    if s in dist:
                        print("%s: %s reachable from %s but has no optimal action" % (scene, t, s))
                        failures += 1
                    continue
                if (row[t] == 5) != (dist.get(s) == 0):
                    print("%s %s %s: Done iff visible violated" % (scene, t, s))
                    failures += 1
                # Follow the optimal actions: a shortest path to a visible state.
                cur, steps = s, 0
                while opt[cur][t] != 5:
                    nxt = next_key(cur, opt[cur][t])
                    if nxt not in G.successors(cur):
                        print("%s %s: action %d from %s is not an edge" % (scene, t, opt[cur][t], cur))
                        failures += 1
                        break
                    cur, steps = nxt, steps + 1
                if steps != dist.get(s, -1):
                    print("%s %s %s: path of %d steps, BFS says %s" % (scene, t, s, steps, dist.get(s)))
                    failures += 1
                checked += 1
        # L* of the episodes: networkx path nodes to the nearest visible state.
        n_ep = 0
        for (sc, start, cls), ls in lstar.items():
            if sc != scene:
                continue
            tname = [t for t in types if t == catalog_name(world_dir, scene, cls)]
            goals = {s for oid, states in vis.items() if oid.split("|")[0] == tname[0] for s in states}
            best = min(len(nx.shortest_path(G, start, g_)) for g_ in goals if nx.has_path(G, start, g_))
            if best != ls:
                print("%s: episode from %s: networkx L* %d, zsnav %d" % (scene, start, best, ls))
                failures += 1
            n_ep += 1
        with h5py.File(os.path.join(d, "images.hdf5"), "r") as im:
            assert set(im.keys()) == set(G.nodes), "images.hdf5 keys differ from graph nodes"
            first = im[next(iter(im.keys()))]
            assert first.dtype == "uint8" and first.ndim == 3 and first.shape[2] == 3
        with h5py.File(os.path.join(d, "depth.hdf5"), "r") as dp:
            first = dp[next(iter(dp.keys()))]
            assert first.dtype == "float32" and first.ndim == 2
        print("%s: %d states, %d targets, %d (state, target) paths, %d episodes checked" %
              (scene, G.number_of_nodes(), len(types), checked, n_ep))
    print("%d failures" % failures)
    return 1 if failures else 0


_names = {}


def catalog_name(world_dir, scene, cls):
    """Class name of a class id: via the graph artifact's object ids."""
    if (scene, cls) not in _names:
        g = h5py.File(os.path.join(world_dir, "graph", scene + ".h5"), "r")
        ids = json.loads(g.attrs["object_ids"])
        ic = g["instance_class"][:]
        for i, c in enumerate(ic):
            if c == cls:
                _names[(scene, cls)] = ids[i].split("|")[0]
                break
    return _names[(scene, cls)]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))

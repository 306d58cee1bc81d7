#!/usr/bin/env python3
"""Generates tests/fixtures/ged/*.json: exact graph edit distances from networkx's graph_edit_distance
with strainmatch's cost model (DESIGN 2.6): node insertion/deletion 1, edge insertion/deletion 1, node
substitution 0 between nodes of the same kind and `relabel_cost` otherwise, edges unlabelled.

Run from the repository root:  python3 scripts/gen_ged_fixtures.py
Deterministic (seeded); needs networkx (tested with 3.6.1). Output:
  pairs.json  - random pairs of small labelled graphs (plus permuted copies and relabelled copies)
  matrix.json - full pairwise matrices over small sets of graphs (for the triangle inequality)
"""
import json
import random
import sys

import networkx as nx

KINDS = ["rigid", "deformed"]


def random_graph(rng, n, p):
    g = nx.Graph()
    for i in range(n):
        g.add_node(i, kind=rng.choice(KINDS))
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < p:
                g.add_edge(i, j)
    return g


def random_forest(rng, n):
    """A forest like a key-frame graph: rigid pieces joined through deformed bands."""
    g = nx.Graph()
    for i in range(n):
        g.add_node(i, kind=KINDS[i % 2] if rng.random() < 0.7 else rng.choice(KINDS))
    for i in range(1, n):
        if rng.random() < 0.85:
            g.add_edge(i, rng.randrange(i))
    return g


def permuted(rng, g):
    perm = list(g.nodes())
    rng.shuffle(perm)
    h = nx.Graph()
    inv = {old: new for new, old in enumerate(perm)}
    for new, old in enumerate(perm):
        h.add_node(new, kind=g.nodes[old]["kind"])
    for a, b in g.edges():
        h.add_edge(inv[a], inv[b])
    return h


def relabelled(rng, g):
    h = g.copy()
    if h.number_of_nodes():
        v = rng.randrange(h.number_of_nodes())
        h.nodes[v]["kind"] = "rigid" if h.nodes[v]["kind"] == "deformed" else "deformed"
    return h


def encode(g):
    nodes = sorted(g.nodes())
    return {
        "kinds": [g.nodes[v]["kind"] for v in nodes],
        "edges": sorted([sorted([a, b]) for a, b in g.edges()]),
    }


def ged(a, b, c):
    return nx.graph_edit_distance(
        a,
        b,
        node_subst_cost=lambda x, y: 0.0 if x["kind"] == y["kind"] else c,
        node_del_cost=lambda x: 1.0,
        node_ins_cost=lambda x: 1.0,
        edge_subst_cost=lambda x, y: 0.0,
        edge_del_cost=lambda x: 1.0,
        edge_ins_cost=lambda x: 1.0,
    )


def iso(a, b):
    return nx.is_isomorphic(a, b, node_match=lambda x, y: x["kind"] == y["kind"])


def main():
    rng = random.Random(20140406)
    costs = [0.0, 0.5, 1.0, 1.5, 2.0, 3.0]
    pairs = []
    kinds_of_pairs = ["random"] * 170 + ["forest"] * 40 + ["permuted"] * 30 + ["relabelled"] * 20
    for idx, how in enumerate(kinds_of_pairs):
        c = 1.0 if idx % 3 == 0 else rng.choice(costs)
        if how == "random":
            a = random_graph(rng, rng.randint(0, 6), rng.choice([0.2, 0.35, 0.5, 0.7]))
            b = random_graph(rng, rng.randint(0, 6), rng.choice([0.2, 0.35, 0.5, 0.7]))
        elif how == "forest":
            a = random_forest(rng, rng.randint(3, 7))
            b = random_forest(rng, rng.randint(3, 7))
        elif how == "permuted":
            a = random_graph(rng, rng.randint(1, 7), rng.choice([0.3, 0.5]))
            b = permuted(rng, a)
        else:
            a = random_graph(rng, rng.randint(1, 6), rng.choice([0.3, 0.5]))
            b = permuted(rng, relabelled(rng, a))
        pairs.append(
            {"how": how, "relabel_cost": c, "a": encode(a), "b": encode(b), "ged": ged(a, b, c), "isomorphic": iso(a, b)}
        )
        print(f"pair {idx + 1}/{len(kinds_of_pairs)}", file=sys.stderr, end="\r")
    with open("tests/fixtures/ged/pairs.json", "w") as f:
        json.dump({"generator": "scripts/gen_ged_fixtures.py", "networkx": nx.__version__, "pairs": pairs}, f, indent=0)
    matrices = []
    for c, count in [(1.0, 12), (0.5, 10), (0.0, 10)]:
        graphs = [random_graph(rng, rng.randint(0, 5), rng.choice([0.3, 0.5])) for _ in range(count - 2)]
        graphs += [random_forest(rng, rng.randint(3, 6)) for _ in range(2)]
        d = [[0.0] * count for _ in range(count)]
        for i in range(count):
            for j in range(i + 1, count):
                d[i][j] = d[j][i] = ged(graphs[i], graphs[j], c)
        matrices.append({"relabel_cost": c, "graphs": [encode(g) for g in graphs], "ged": d})
    with open("tests/fixtures/ged/matrix.json", "w") as f:
        json.dump({"generator": "scripts/gen_ged_fixtures.py", "networkx": nx.__version__, "matrices": matrices}, f, indent=0)
    print(file=sys.stderr)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Generates tests/fixtures/ged/*.json: exact graph edit distances from networkx's graph_edit_distance
with strainmatch's cost model (DESIGN 2.6): node insertion/deletion 1, edge insertion/deletion 1, node
substitution 0 between nodes of the same kind and `relabel_cost` otherwise, edges unlabelled.

Every pair is also solved by a plain brute force over all partial node mappings written here
(`brute_force`), and the two must agree where networkx is exact. networkx 3.6.1 is NOT exact when a
substitution costs at least a deletion plus an insertion (relabel_cost >= 2): its branching in
`get_edit_ops` never revisits a node whose first linear-assignment choice was a deletion, e.g.
r-r vs d-r with relabel_cost 3 gives 4 where substituting gives 3. So pairs with relabel_cost >= 2 keep
the brute-force value as the reference and record networkx's value separately.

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


def brute_force(a, b, c):
    """Minimum over every partial injective node mapping of the edit path cost (the definition)."""
    ea = {tuple(sorted(e)) for e in a.edges()}
    eb = {tuple(sorted(e)) for e in b.edges()}
    na, nb = list(a.nodes()), list(b.nodes())
    best = float("inf")

    def rec(i, mapping, used, node_cost):
        nonlocal best
        if i == len(na):
            preserved = sum(
                1
                for x, y in ea
                if mapping[x] is not None and mapping[y] is not None and tuple(sorted((mapping[x], mapping[y]))) in eb
            )
            total = node_cost + (len(nb) - len(used)) + len(ea) + len(eb) - 2 * preserved
            best = min(best, total)
            return
        u = na[i]
        mapping[u] = None
        rec(i + 1, mapping, used, node_cost + 1.0)
        for v in nb:
            if v not in used:
                mapping[u] = v
                sub = 0.0 if a.nodes[u]["kind"] == b.nodes[v]["kind"] else c
                rec(i + 1, mapping, used | {v}, node_cost + sub)
        del mapping[u]

    rec(0, {}, frozenset(), 0.0)
    return best


def iso(a, b):
    return nx.is_isomorphic(a, b, node_match=lambda x, y: x["kind"] == y["kind"])


def main():
    rng = random.Random(20140406)
    costs = [0.0, 0.5, 1.0, 1.5]
    pairs = []
    kinds_of_pairs = ["random"] * 170 + ["forest"] * 40 + ["permuted"] * 30 + ["relabelled"] * 20
    kinds_of_pairs += ["random"] * 30 + ["relabelled"] * 10  # relabel_cost >= 2: brute force is the reference
    for idx, how in enumerate(kinds_of_pairs):
        c = 1.0 if idx % 3 == 0 else rng.choice(costs)
        if idx >= 260:
            c = rng.choice([2.0, 3.0])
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
        nx_value = ged(a, b, c)
        bf_value = brute_force(a, b, c)
        if c < 2.0 and abs(nx_value - bf_value) > 1e-9:
            sys.exit(f"pair {idx}: networkx {nx_value} != brute force {bf_value} with relabel_cost {c} < 2")
        pairs.append(
            {
                "how": how,
                "relabel_cost": c,
                "a": encode(a),
                "b": encode(b),
                "ged": bf_value,
                "networkx": nx_value,
                "networkx_exact": c < 2.0,
                "isomorphic": iso(a, b),
            }
        )
        print(f"pair {idx + 1}/{len(kinds_of_pairs)}", file=sys.stderr, end="\r")
    wrong = [p for p in pairs if abs(p["networkx"] - p["ged"]) > 1e-9]
    print(f"\nnetworkx differs from brute force on {len(wrong)} pairs, all with relabel_cost >= 2", file=sys.stderr)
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
                assert abs(d[i][j] - brute_force(graphs[i], graphs[j], c)) < 1e-9
        matrices.append({"relabel_cost": c, "graphs": [encode(g) for g in graphs], "ged": d})
    with open("tests/fixtures/ged/matrix.json", "w") as f:
        json.dump({"generator": "scripts/gen_ged_fixtures.py", "networkx": nx.__version__, "matrices": matrices}, f, indent=0)
    print(file=sys.stderr)


if __name__ == "__main__":
    main()

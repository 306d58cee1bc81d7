#!/usr/bin/env python3
"""Generates tests/fixtures/sw/biopython_local.json: Smith-Waterman cases scored by Biopython.

Each case is a random alphabet of K symbols, a random affinity (substitution) matrix over it, a linear gap
penalty and two random label sequences. Biopython's PairwiseAligner (mode "local", the same substitution
matrix, open_gap_score = extend_gap_score = -gap) gives the reference score; when it reports exactly one
optimal alignment, its aligned pairs are stored as well (our tie-breaking may pick another co-optimal path
otherwise, so only the score is comparable then).

Half of the cases build the affinity as the paper does (random centres, D = pairwise Euclidean distance,
A = mean(D) - D, gap = beta * mean(D)) and store the centres so that `Affinity::from_centres` is checked
too; the other half use an arbitrary, non-symmetric matrix, since the Rust aligner is generic in its scoring.

Run from the repository root:  python3 scripts/gen_sw_fixtures.py
Needs: numpy, biopython (tested with Biopython 1.88, numpy 2.4).
"""

import json
import string

import numpy as np
from Bio import Align
from Bio.Align import substitution_matrices

SEED = 20140405
CASES = 300
OUT = "tests/fixtures/sw/biopython_local.json"


def aligned_pairs(alignment):
    """Matched (i, j) index pairs of a Biopython alignment, in order."""
    pairs = []
    a_blocks, b_blocks = alignment.aligned
    for (a0, a1), (b0, b1) in zip(a_blocks, b_blocks):
        for t in range(a1 - a0):
            pairs.append([int(a0 + t), int(b0 + t)])
    return pairs


def main():
    rng = np.random.default_rng(SEED)
    cases = []
    unique = 0
    for case in range(CASES):
        k = int(rng.integers(2, 9))
        alphabet = string.ascii_uppercase[:k]
        centres = None
        if case % 2 == 0:
            dim = int(rng.integers(1, 6))
            c = rng.normal(size=(k, dim))
            d = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2))
            dbar = d.mean()
            affinity = dbar - d
            beta = float(rng.choice([0.0, 1.0 / 6.0, rng.uniform(0.05, 0.6)]))
            gap = beta * dbar
            centres = c.tolist()
        else:
            affinity = rng.uniform(-1.0, 1.0, size=(k, k))
            beta = None
            gap = float(rng.uniform(0.0, 0.8))
        n = int(rng.integers(1, 31))
        m = int(rng.integers(1, 31))
        a = [int(x) for x in rng.integers(0, k, size=n)]
        b = [int(x) for x in rng.integers(0, k, size=m)]

        aligner = Align.PairwiseAligner()
        aligner.mode = "local"
        aligner.substitution_matrix = substitution_matrices.Array(alphabet=alphabet, dims=2, data=affinity)
        aligner.open_gap_score = -gap
        aligner.extend_gap_score = -gap
        sa = "".join(alphabet[x] for x in a)
        sb = "".join(alphabet[x] for x in b)
        score = float(aligner.score(sa, sb))
        alignments = aligner.align(sa, sb)
        try:
            count = len(alignments)
        except OverflowError:
            count = -1
        pairs = None
        if count == 1 and score > 0:
            pairs = aligned_pairs(alignments[0])
            unique += 1
        cases.append(
            {
                "k": k,
                "affinity": affinity.tolist(),
                "centres": centres,
                "beta": beta,
                "gap": gap,
                "a": a,
                "b": b,
                "score": score,
                "optimal_alignments": count,
                "pairs": pairs,
            }
        )
    with open(OUT, "w") as f:
        json.dump({"generator": "scripts/gen_sw_fixtures.py", "seed": SEED, "cases": cases}, f)
        f.write("\n")
    print(f"{len(cases)} cases, {unique} with a unique optimal alignment -> {OUT}")


if __name__ == "__main__":
    main()

"""Cue-level choice of the pool model's grouping on calibration cues only (issue 12, audition3).

Run: ``python benchmarks/bench_audition_groups.py`` (``BVM_BENCH_CUE_CACHE``, ``BVM_BENCH_BLOCKS``
as in ``bench_audition.py``, whose simulated cues it shares). For every leave-one-head-out fold
of the benchmark, inside that fold's calibration pool (never the test head), each pool head's
blocks are scored by models built from the other pool heads: one pooled table (``none``) and
the :class:`~bvm.audition.multicondition.MixturePlan` groupings ``heads`` and ``heads_rooms``,
all with the fold's tempering weights. Printed: mean capped site error (deg, capped at
``ERROR_CAP_DEG``) / mean log score of the true site (nats per block), over all blocks, and the
error on the anechoic 30 dB blocks.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp

import bench_audition as b
from bvm.audition.model import front_back_mirror, front_back_term
from bvm.audition.multicondition import (ERROR_CAP_DEG, CueSamples, MixturePlan, cue_tables, fit_tempering_fb,
                                         group_tables, site_log_ratios)

GROUPINGS = ("none", "heads", "heads_rooms")


def _z(test: CueSamples, tables, w) -> np.ndarray:
    """Tempered log-ratio ``w_itd lr_ITD + w_ild L + w_fb fb(L)`` of every block against every site."""
    lt, ll = site_log_ratios(test, tables, b.BENCH_CONFIG)
    return w[0] * lt + w[1] * ll + w[2] * front_back_term(ll, front_back_mirror(test.site_azimuth), axis=1)


def _scores(z: np.ndarray, site: np.ndarray) -> tuple[float, float]:
    n = z.shape[1]
    d = np.abs((np.argmax(z, axis=1) - site + n // 2) % n - n // 2) * (360.0 / n)
    return (float(np.mean(np.minimum(d, ERROR_CAP_DEG))),
            float(np.mean(z[np.arange(site.size), site] - logsumexp(z, axis=1))))


def main() -> None:
    cfg = b.BENCH_CONFIG
    samples = b.calibration_samples()
    names = list(samples)
    print("| pool without | " + " | ".join(GROUPINGS) + " | anechoic 30 dB: " + " / ".join(GROUPINGS) + " |")
    print("|---|" + "---|" * (len(GROUPINGS) + 1))
    for fold in names:
        pool = CueSamples.concat([samples[k] for k in names if k != fold and k not in b.POOL_EXCLUDE])
        w = fit_tempering_fb(pool, cfg, criterion="error")[:3]
        acc = {g: [] for g in GROUPINGS}
        acc30 = {g: [] for g in GROUPINGS}
        for h in np.unique(pool.head):
            test, train = pool.subset(pool.head == h), pool.subset(pool.head != h)
            pooled = cue_tables(train, cfg)
            z0 = _z(test, pooled, w)
            an30 = (test.rt60_s == 0) & (test.snr_db == 30)
            for g in GROUPINGS:
                if g == "none":
                    z = z0
                else:
                    mp = MixturePlan(groups=g)
                    comps = [_z(test, group_tables(train.subset(r), pooled, cfg, mp.sd_prior_blocks), w)
                             for _, r in mp.group_masks(train)]
                    k = len(comps)
                    # log sum_k pi_k N_k: pooled prior pi_0, the groups sharing the rest
                    lp = np.array([math.log(mp.pooled_prior)] + [math.log((1 - mp.pooled_prior) / k)] * k)
                    z = logsumexp(np.stack([z0, *comps]) + lp[:, None, None], axis=0)
                acc[g].append(_scores(z, test.site))
                acc30[g].append(_scores(z[an30], test.site[an30])[0])
        cells = [f"{np.mean([a[0] for a in acc[g]]):.2f} / {np.mean([a[1] for a in acc[g]]):.2f}" for g in GROUPINGS]
        c30 = " / ".join(f"{np.mean(acc30[g]):.2f}" for g in GROUPINGS)
        print(f"| {fold} | " + " | ".join(cells) + f" | {c30} |", flush=True)


if __name__ == "__main__":
    main()

"""The dispersion of real games: how much more a pairing's games vary than binomial ones.

Reads a campaign database (a real campaign's ledger: every folded game with its pairing,
corner kicks and successes) and prints, per pairing (cluster, formation, opponent), its
games, rate, Pearson chi-square against binomial games of its pooled rate and the
dispersion index (chi-square over its degrees of freedom: about 1 for independent
kicks); then the pooled index with its 95% interval and p-value
(`common/stats/dispersion.py`). Excluded results are left out.

    python benchmarks/bench_dispersion.py --db helios.db [--markdown OUT.md]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cornerfarm.common.stats.dispersion import Dispersion, dispersion
from cornerfarm.coordinator.store import Store


def of_database(path: Path) -> Dispersion:
    store = Store.read_only(path)
    try:
        games: dict[tuple[str, ...], list[tuple[int, int]]] = {}
        for entry in store.ledger():
            if not entry.excluded:
                pairing = (entry.cluster, entry.formation, entry.opponent)
                games.setdefault(pairing, []).append((entry.n, entry.k))
        return dispersion(games)
    finally:
        store.close()


def markdown(found: Dispersion, source: str) -> str:
    lo, hi = found.interval()
    lines = [
        f"Games of {source}: {sum(p.games for p in found.pairings)} in "
        f"{len(found.pairings)} pairings ({found.skipped} with fewer than two games or no "
        "spread left out).",
        "",
        "| pairing | games | rate | chi-square | dof | index | p |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in found.pairings:
        lines.append(
            f"| {'/'.join(p.pairing)} | {p.games} | {p.rate:.3f} | {p.chi2:.1f} | {p.dof} "
            f"| {p.index:.2f} | {p.p_value:.3f} |"
        )
    lines += [
        f"| **pooled** | {sum(p.games for p in found.pairings)} | | {found.chi2:.1f} | "
        f"{found.dof} | **{found.index:.2f}** [{lo:.2f}, {hi:.2f}] | {found.p_value:.3g} |",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", type=Path, required=True, help="a campaign database")
    parser.add_argument("--markdown", type=Path, metavar="OUT.md", help="the table, for docs")
    args = parser.parse_args()
    found = of_database(args.db)
    text = markdown(found, args.db.name)
    print(text, end="")
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()

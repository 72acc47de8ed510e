"""A campaign file: read once into a frozen Campaign, every problem reported.

Each problem names the file, the line and the key, so a user fixes them all in one pass.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec

from cornerfarm.common import messages as wire
from cornerfarm.common.campaign import pins, situated
from cornerfarm.common.campaign.backends import spec_of
from cornerfarm.common.campaign.fingerprint import digest, fingerprint_body
from cornerfarm.common.campaign.jobs import probe_jobs
from cornerfarm.common.campaign.model import (
    TOP_KEYS,
    Backend,
    Campaign,
    Formation,
    Opponent,
)
from cornerfarm.common.campaign.sections import SectionReader
from cornerfarm.common.errors import ConfigError, DecodeError
from cornerfarm.common.opponents.clusters_file import load_all_clusters
from cornerfarm.common.situations import Situation
from cornerfarm.common.stats.policy import DecisionPolicy, Rule, Unit
from cornerfarm.common.yamlsource import KeyPath, load_with_lines


def example_path(name: str = "paper.yaml") -> Path:
    """Path of a campaign shipped with cornerfarm (examples/)."""
    return Path(str(resources.files("cornerfarm.examples").joinpath(name)))


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file; ConfigError lists every problem."""
    source = Path(path)
    data, lines = load_with_lines(source, defer_twice=True)
    return _Reader(source, lines).campaign(data)


class _Reader(SectionReader):
    """The whole file: its sections, then its teams (formations, opponents, clusters)."""

    def campaign(self, data: Any) -> Campaign:
        top = self.mapping(data, ())
        self.top = top
        if data is None:
            self.problem((), "the file is empty")
        self.unknown_keys(top, TOP_KEYS, ())
        name = self.typed(top, "campaign", str, "", ())
        if "campaign" not in top:
            self.problem(("campaign",), "missing: the campaign's name")
        self.fits_the_wire(name, ("campaign",))
        seed = self.typed(top, "seed", int, 1, ())
        if not -(2**63) <= seed < 2**63:
            self.problem(("seed",), f"must fit in 64 bits, got {seed}")
        games = self.games(top.get("games"))
        self.studied = situated.read_situations(self, top.get("situations"), games.success)
        formations = self.formations(top.get("formations"))
        backend, params = self.backend(top.get("backend"))
        opponents = self.opponents(top.get("opponents"), formations, backend)
        situated.formations_fit(self, formations, opponents, self.studied)
        decision = self.decision(top.get("decision"))
        bus = self.bus(top.get("bus"))
        store = self.mapping(top.get("store"), ("store",))
        self.unknown_keys(store, {"path"}, ("store",))
        store_path = Path(self.typed(store, "path", str, f"{name or 'campaign'}.db", ("store",)))
        if not store_path.is_absolute():
            store_path = self.source.parent / store_path
        per_team, per_team_min = self.per_team(top.get("per_team"))
        clusterings = self.clusters_from(top.get("clusters_from"))
        clusters = None if clusterings is None else clusterings.get(Situation.CORNER_KICK)
        opponents, members = self.apply_clusters(opponents, clusters)
        opponents, by_situation = situated.apply_situation_clusters(
            self, opponents, clusterings, self.studied, top.get("clusters_from")
        )
        spec = None if backend is None else spec_of(backend)
        if spec is not None:
            self.backend_specs(spec.check, params, formations, opponents)
        for at, success in self.successes(games.success):
            known = None if spec is None else spec.outcomes(success)
            for i, outcome in enumerate(success):
                if known is not None and outcome not in known:
                    self.problem((*at, i), f"{outcome!r} is not an outcome of backend "
                                 f"{backend}: one of {', '.join(sorted(known))}")  # fmt: skip
        decision = self.unit_for(decision, top.get("decision"), backend, params)
        pinned = self.pins(top.get("pins"), backend, formations, opponents)
        odd = self.odd_workers(top.get("odd_workers"))
        if self.problems:
            raise ConfigError(self.problems)
        assert decision is not None and backend is not None
        campaign = Campaign(
            name=name,
            seed=seed,
            formations=tuple(formations),
            opponents=tuple(opponents),
            decision=decision,
            games=games,
            backend=backend,
            backend_params=params,
            bus=bus,
            store_path=store_path,
            per_team=per_team,
            per_team_min_games=per_team_min,
            members=tuple(members),
            partition=None if clusters is None else clusters.partition.to_dict(),
            threshold=None if clusters is None else clusters.threshold,
            distance=None if clusters is None else str(clusters.distance),
            support=0 if clusters is None else clusters.support,
            source=self.source,
            pins=pinned,
            odd_workers=odd,
            situations=self.studied,
            situation_members={s: m for s, (m, _) in by_situation.items()},
            situation_clusterings={s: c for s, (_, c) in by_situation.items()},
        )
        self.jobs_travel(campaign)
        if self.problems:
            raise ConfigError(self.problems)
        return _with_fingerprint(campaign)

    def successes(self, success: tuple[str, ...]) -> list[tuple[KeyPath, tuple[str, ...]]]:
        """Each list of success outcomes the file gives, with its key."""
        out: list[tuple[KeyPath, tuple[str, ...]]] = [(("games", "success"), success)]
        raw = self.top.get("situations")
        for i, plan in enumerate(self.studied):
            given = isinstance(raw, list) and i < len(raw) and isinstance(raw[i], dict)
            if given and "success" in raw[i]:
                out.append((("situations", i, "success"), plan.success))
        return out

    def jobs_travel(self, campaign: Campaign) -> None:
        """Every job of the campaign keeps the wire's bounds (a job that cannot travel
        would be refused by every worker, and its lease would run out forever)."""
        for job in probe_jobs(campaign):
            try:
                wire.check(msgspec.structs.replace(job, attempt=1))  # probes are attempt 0
            except DecodeError as exc:
                self.problem((), f"its jobs cannot travel on the bus: {exc}")
                return

    def formations(self, data: Any) -> list[Formation]:
        key: KeyPath = ("formations",)
        if not isinstance(data, list) or not data:
            self.problem(key, "expected a non-empty list of formations ({name: ..., ...})")
            return []
        out: list[Formation] = []
        for i, entry in enumerate(data):
            entry = self.mapping(entry, (*key, i))
            fname = self.typed(entry, "name", str, "", (*key, i))
            if not fname:
                self.problem((*key, i, "name"), "every formation needs a name")
                continue
            self.fits_the_wire(fname, (*key, i, "name"))
            self.few_enough_keys(entry, (*key, i))
            if fname in {f.name for f in out}:
                self.problem((*key, i, "name"), f"formation {fname!r} is listed twice")
                continue
            plays = situated.formation_situations(self, entry, (*key, i), self.studied)
            spec = {k: v for k, v in entry.items() if k != "situations"}
            out.append(Formation(name=fname, spec=spec, situations=plays))
        return out

    def opponents(
        self, data: Any, formations: list[Formation], backend: Backend | None
    ) -> list[Opponent]:
        key: KeyPath = ("opponents",)
        if not isinstance(data, list) or not data:
            self.problem(key, "expected a non-empty list of opponents ({name, cluster, ...})")
            return []
        out: list[Opponent] = []
        for i, entry in enumerate(data):
            at: KeyPath = (*key, i)
            entry = self.mapping(entry, at)
            oname = self.typed(entry, "name", str, "", at)
            cluster = self.typed(entry, "cluster", (str, int), "", at) or ""
            if not oname:
                self.problem((*at, "name"), "every opponent needs a name")
                continue
            self.fits_the_wire(oname, (*at, "name"))
            self.few_enough_keys(entry, at)
            self.fits_the_wire(str(cluster), (*at, "cluster"))
            if oname in {o.name for o in out}:
                self.problem((*at, "name"), f"opponent {oname!r} is listed twice")
                continue
            if cluster in ("", None) and "clusters_from" not in self.top:
                self.problem((*at, "cluster"), f"opponent {oname!r} needs a cluster")
                continue
            situated.cluster_name_problem(self, str(cluster), (*at, "cluster"))
            clusters = situated.opponent_clusters(self, entry, at, self.studied)
            flat, per = situated.split_rates(self, entry.get("true_rates"), at, self.studied)
            rates: dict[str, float] = {}
            if not per:
                names = [f.name for f in formations]
                rates = self.true_rates(entry, flat, (*at, "true_rates"), names, backend)
            by_situation = {}
            for s in per:
                playing = [f.name for f in formations if f.plays(s)]
                where = (*at, "true_rates", str(s))
                by_situation[s] = self.true_rates(entry, per[s], where, playing, backend)
            spec = {k: v for k, v in entry.items() if k not in ("true_rates", "clusters")}
            out.append(
                Opponent(
                    name=oname,
                    cluster=str(cluster),
                    spec=spec,
                    true_rates=rates,
                    clusters=clusters,
                    situation_rates=by_situation,
                )
            )
        return out

    def pins(
        self,
        data: Any,
        backend: Backend | None,
        formations: list[Formation],
        opponents: list[Opponent],
    ) -> dict[str, str]:
        """`pins:` item -> value: what every result must have been played with."""
        key: KeyPath = ("pins",)
        if data is None or backend is None:
            return {}
        entry = self.mapping(data, key)
        known = spec_of(backend).known_pins(
            [f.name for f in formations], [o.name for o in opponents]
        )
        out = {}
        for name, value in entry.items():
            if str(name) not in known:
                self.problem((*key, name), f"not an item backend {backend} reports; items: "
                             f"{', '.join(sorted(known))}")  # fmt: skip
                continue
            problem = pins.value_problem(str(name), value)
            if problem is not None:
                self.problem((*key, name), problem)
                continue
            out[str(name)] = value
        return out

    def unit_for(
        self,
        decision: DecisionPolicy | None,
        data: Any,
        backend: Backend | None,
        params: dict[str, Any],
    ) -> DecisionPolicy | None:
        """The proven rules' unit of evidence, as right for the campaign's games when the
        file does not say: games whose kicks are not independent (real games, synthetic
        ones with a dispersion) are counted as games by the odds rule; GLR, which has no
        game form, must be told `unit: kick` to run on them."""
        if decision is None or backend is None:
            return decision
        said = isinstance(data, dict) and "unit" in data
        if said or spec_of(backend).kicks_independent(params):
            return decision
        if decision.rule == Rule.ODDS:
            return dataclasses.replace(decision, unit=Unit.GAME)
        if decision.rule == Rule.GLR:
            self.problem(("decision", "rule"), "GLR counts corner kicks, and its proof needs "
                         "them independent, which the kicks of one game are not (real games "
                         "vary about 1.3 times the binomial variance: docs/measured.md); use "
                         "rule odds (it counts games), or say `unit: kick` to run GLR with "
                         "that assumption")  # fmt: skip
        return decision

    def clusters_from(self, data: Any) -> Any:
        if data is None:
            return None
        if not isinstance(data, str):
            self.problem(("clusters_from",), f"expected the path of a clusters file, got {data!r}")
            return None
        path = Path(data) if Path(data).is_absolute() else self.source.parent / data
        try:
            return load_all_clusters(path)
        except ConfigError as exc:
            self.problems.extend(exc.problems)
            return None

    def apply_clusters(
        self, opponents: list[Opponent], clusters: Any
    ) -> tuple[list[Opponent], list[Opponent]]:
        """Opponents take cluster and distribution from the clusters file; its other teams
        are kept as members for the Selector."""
        if clusters is None:
            return opponents, []
        out = []
        played = {o.name for o in opponents}
        for i, opponent in enumerate(opponents):
            found = clusters.cluster_of(opponent.name)
            if found is None:
                if not opponent.cluster:
                    self.problem(
                        ("opponents", i, "name"),
                        f"opponent {opponent.name!r} has no cluster here and is not in the "
                        "clusters file",
                    )
                out.append(opponent)
                continue
            team = next(t for t in found.teams if t.name == opponent.name)
            if opponent.cluster and opponent.cluster != found.name:
                self.problem(
                    ("opponents", i, "cluster"),
                    f"opponent {opponent.name!r} is in cluster {opponent.cluster!r} here but "
                    f"in {found.name!r} in the clusters file",
                )
            out.append(
                dataclasses.replace(
                    opponent,
                    cluster=opponent.cluster or found.name,
                    distribution=tuple(team.distribution),
                    corners=team.corners,
                    positions=team.positions,
                    position_error=team.position_error,
                )
            )
        members = [
            situated.member(t, c.name)
            for c in clusters.clusters
            for t in c.teams
            if t.name not in played
        ]
        return out, members

    def backend_specs(
        self,
        check: Callable[[str, dict[str, Any]], list[str]],
        params: dict[str, Any],
        formations: list[Formation],
        opponents: list[Opponent],
    ) -> None:
        """The backend's own declaration of its params and its teams' entries."""
        for problem in check("params", params):
            self.problem(("backend", "params"), problem)
        for i, f in enumerate(formations):
            for problem in check("formation", f.spec):
                self.problem(("formations", i), problem)
        for i, o in enumerate(opponents):
            for problem in check("opponent", o.spec):
                self.problem(("opponents", i), problem)

    def true_rates(
        self,
        entry: dict[str, Any],
        raw: Any,
        where: KeyPath,
        formations: list[str],
        backend: Backend | None,
    ) -> dict[str, float]:
        """{formation: rate}, read from `raw` at key `where` (the opponent's `true_rates`,
        or its rates in one situation)."""
        rates = self.mapping(raw, where)
        out: dict[str, float] = {}
        for fname, rate in rates.items():
            if fname not in formations:
                self.problem(
                    (*where, fname),
                    f"no formation named {fname!r} here; formations: {', '.join(formations)}",
                )
            elif isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 <= rate <= 1:
                self.problem(
                    (*where, fname),
                    f"a success rate must be a number in [0, 1], got {rate!r}",
                )
            else:
                out[fname] = float(rate)
        if backend is not None and spec_of(backend).needs_true_rates:
            for fname in formations:
                if fname not in rates and "true_rates" in entry:
                    self.problem(where, f"missing the rate of formation {fname!r}")
            if "true_rates" not in entry:
                self.problem(
                    where,
                    "backend synthetic needs true_rates: {formation: rate} for every opponent",
                )
        return out


def _with_fingerprint(campaign: Campaign) -> Campaign:
    return dataclasses.replace(campaign, fingerprint=digest(fingerprint_body(campaign)))

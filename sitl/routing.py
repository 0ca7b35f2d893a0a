"""MAVLink routing between the SITL's links, as an ArduPilot flight controller does it.

A real ArduSub forwards between its telemetry ports (ArduPilot's
``GCS_MAVLink/MAVLink_routing.cpp``; mavlink.io "Routing"), so a ground station on one
link reaches a companion computer's component on another. The SITL does the same between
``--listen`` and every ``--out`` link: it learns on which link each (sysid, compid) was
seen (up to ``max_routes``), handles and forwards broadcasts, sends an addressed message
only where its target was seen (the vehicle gets one for a component of its system never
seen, ArduPilot's rule 1e), and never forwards back to the link a message came from nor to
a link where its sender was seen. The one departure: a non-heartbeat broadcast goes to
every other link, not only to links with a learned route, so a ground station on a
``udpout`` link sees the components before it has sent anything. The rules in full:
docs/sitl-mavlink.md "Routing between links".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

L = TypeVar("L")

# ArduPilot's MAVLINK_MAX_ROUTES.
DEFAULT_MAX_ROUTES = 20


@dataclass(frozen=True)
class Decision(Generic[L]):
    """Where one message goes: handled here (``local``) and/or the links to resend it on."""

    local: bool
    forward: tuple[L, ...]


class Router(Generic[L]):
    """Learned routes of (sysid, compid) -> links, and the forwarding decision per message."""

    def __init__(
        self, sysid: int, compid: int, links: Sequence[L], max_routes: int = DEFAULT_MAX_ROUTES
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self.links: tuple[L, ...] = tuple(links)
        self.max_routes = max_routes
        # (sysid, compid) -> links it was seen on, in the order learned.
        self.routes: dict[tuple[int, int], list[L]] = {}
        self._n_routes = 0

    def learn(self, link: L, src_sys: int, src_comp: int) -> None:
        """Remember that (src_sys, src_comp) talks on ``link`` (a full table learns no more)."""
        if src_sys == 0 or (src_sys == self.sysid and src_comp == self.compid):
            return
        key = (src_sys, src_comp)
        seen = self.routes.get(key)
        if seen is not None and link in seen:
            return
        if self._n_routes >= self.max_routes:
            return
        self._n_routes += 1
        if seen is None:
            self.routes[key] = [link]
        else:
            seen.append(link)

    def seen_on(self, sysid: int, compid: int | None = None) -> list[L]:
        """Links where ``sysid`` (and ``compid``, when given) was seen."""
        out: list[L] = []
        for (s, c), links in self.routes.items():
            if s == sysid and (compid is None or c == compid):
                out.extend(x for x in links if x not in out)
        return out

    def route(
        self,
        link: L,
        src_sys: int,
        src_comp: int,
        target_system: int | None,
        target_component: int | None,
    ) -> Decision[L]:
        """Learn the sender's route, then decide where its message goes (module docstring)."""
        if src_sys == self.sysid and src_comp == self.compid:
            return Decision(True, ())  # our own message looped back: never forwarded
        self.learn(link, src_sys, src_comp)
        exclude = set(map(id, self.routes.get((src_sys, src_comp), ())))
        exclude.add(id(link))
        if target_system is None or target_system == 0:
            return Decision(True, tuple(x for x in self.links if id(x) not in exclude))
        if target_system == self.sysid:
            if target_component is None or target_component == 0:
                candidates = self.seen_on(self.sysid)
                local = True
            elif target_component == self.compid:
                return Decision(True, ())
            else:
                candidates = self.seen_on(self.sysid, target_component)
                local = False
        else:
            candidates = self.seen_on(target_system)
            local = False
        forward = tuple(x for x in candidates if id(x) not in exclude)
        if not forward and target_system == self.sysid:
            local = True  # ArduPilot rule 1e: for our system and no route: ours to judge
        return Decision(local, forward)

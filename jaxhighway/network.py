"""Road networks built on the host, as highway-env builds them, then frozen into a
`LaneTable` (device arrays) and a `RoadSpec` (static topology). Port of
highway_env/road/lane.py's lane constructors and road/road.py::RoadNetwork (highway-env
1.12.1).

A scenario's `make_road` calls the same constructors with the same arguments as
highway-env's `_make_road`, so every derived attribute (headings by `np.arctan2`, lengths
by `np.linalg.norm`, spawn points by `lane.position`) is the same float64 value.
"""

import dataclasses

import numpy as np

from jaxhighway.lanes import CIRCULAR, SINE, STRAIGHT, LaneTable, table_from_rows

DEFAULT_WIDTH = 4.0
NONE, STRIPED, CONTINUOUS, CONTINUOUS_LINE = 0, 1, 2, 3  # highway-env's LineType


class StraightLane:
    """Source: highway_env/road/lane.py::StraightLane."""

    kind = STRAIGHT

    def __init__(self, start, end, width=DEFAULT_WIDTH, line_types=None, forbidden=False,
                 speed_limit=20.0, priority=0):  # fmt: skip
        self.start = np.array(start, dtype=float)
        self.end = np.array(end, dtype=float)
        self.width = width
        self.heading = np.arctan2(self.end[1] - self.start[1], self.end[0] - self.start[0])
        self.length = np.linalg.norm(self.end - self.start)
        self.line_types = tuple(line_types or (STRIPED, STRIPED))
        self.direction = (self.end - self.start) / self.length
        self.direction_lateral = np.array([-self.direction[1], self.direction[0]])
        self.forbidden = forbidden
        self.priority = priority
        self.speed_limit = speed_limit

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        return self.start + longitudinal * self.direction + lateral * self.direction_lateral

    def local_coordinates(self, position) -> tuple[float, float]:
        delta = np.asarray(position) - self.start
        return float(np.dot(delta, self.direction)), float(np.dot(delta, self.direction_lateral))

    def heading_at(self, longitudinal: float) -> float:
        return self.heading

    def row(self) -> dict:
        return dict(
            kind=self.kind, start=self.start, direction=self.direction,
            direction_lateral=self.direction_lateral, heading=self.heading,
            length=self.length, width=self.width, amplitude=0.0, pulsation=0.0, phase=0.0,
            radius=1.0, clockwise=1.0, speed_limit=self.speed_limit,
            forbidden=self.forbidden,
        )  # fmt: skip


class SineLane(StraightLane):
    """Source: highway_env/road/lane.py::SineLane."""

    kind = SINE

    def __init__(self, start, end, amplitude, pulsation, phase, width=DEFAULT_WIDTH,
                 line_types=None, forbidden=False, speed_limit=20.0, priority=0):  # fmt: skip
        super().__init__(start, end, width, line_types, forbidden, speed_limit, priority)
        self.amplitude = amplitude
        self.pulsation = pulsation
        self.phase = phase

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        offset = self.amplitude * np.sin(self.pulsation * longitudinal + self.phase)
        return super().position(longitudinal, lateral + offset)

    def local_coordinates(self, position) -> tuple[float, float]:
        longitudinal, lateral = super().local_coordinates(position)
        return longitudinal, lateral - self.amplitude * np.sin(
            self.pulsation * longitudinal + self.phase
        )

    def heading_at(self, longitudinal: float) -> float:
        return self.heading + np.arctan(
            self.amplitude * self.pulsation * np.cos(self.pulsation * longitudinal + self.phase)
        )

    def row(self) -> dict:
        return {**super().row(), "amplitude": self.amplitude, "pulsation": self.pulsation,
                "phase": self.phase}  # fmt: skip


class CircularLane:
    """Source: highway_env/road/lane.py::CircularLane."""

    kind = CIRCULAR

    def __init__(self, center, radius, start_phase, end_phase, clockwise=True,
                 width=DEFAULT_WIDTH, line_types=None, forbidden=False, speed_limit=20.0,
                 priority=0):  # fmt: skip
        self.center = np.array(center, dtype=float)
        self.radius = radius
        self.start_phase = start_phase
        self.end_phase = end_phase
        self.clockwise = clockwise
        self.direction = 1 if clockwise else -1
        self.width = width
        self.line_types = tuple(line_types or (STRIPED, STRIPED))
        self.forbidden = forbidden
        self.length = radius * (end_phase - start_phase) * self.direction
        self.priority = priority
        self.speed_limit = speed_limit

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        phi = self.direction * longitudinal / self.radius + self.start_phase
        return self.center + (self.radius - lateral * self.direction) * np.array(
            [np.cos(phi), np.sin(phi)]
        )

    def heading_at(self, longitudinal: float) -> float:
        phi = self.direction * longitudinal / self.radius + self.start_phase
        return phi + np.pi / 2 * self.direction

    def local_coordinates(self, position) -> tuple[float, float]:
        delta = np.asarray(position) - self.center
        phi = np.arctan2(delta[1], delta[0])
        phi = self.start_phase + ((phi - self.start_phase + np.pi) % (2 * np.pi) - np.pi)
        r = np.linalg.norm(delta)
        return self.direction * (phi - self.start_phase) * self.radius, self.direction * (
            self.radius - r
        )

    def row(self) -> dict:
        zero2 = np.zeros(2)
        return dict(
            kind=self.kind, start=self.center, direction=zero2, direction_lateral=zero2,
            heading=self.start_phase, length=self.length, width=self.width, amplitude=0.0,
            pulsation=0.0, phase=0.0, radius=self.radius, clockwise=float(self.direction),
            speed_limit=self.speed_limit, forbidden=self.forbidden,
        )  # fmt: skip


LaneIndex = tuple[str, str, int]


@dataclasses.dataclass(frozen=True)
class RoadSpec:
    """Static topology of a frozen road network, one entry per lane id (graph order).

    Attributes:
        names: highway-env's (from, to, id) of each lane.
        line_types: (left, right) LineType of each lane, for rendering.
        left, right: the lane id - 1 / id + 1 on the same road, -1 where there is none
            (`RoadNetwork.side_lanes`).
        road_lanes: lane ids of each lane's road (`all_side_lanes`).
        next_lanes: candidate continuations of each lane for `next_lane` without a route,
            in highway-env's order: on a next road with as many lanes, the same id;
            otherwise all of its lanes.
        connected: (lane, offset [m]) pairs searched for neighbours with
            `neighbour_vehicles_connected_lanes`, the lane itself first.
    """

    names: tuple[LaneIndex, ...]
    line_types: tuple[tuple[int, int], ...]
    left: tuple[int, ...]
    right: tuple[int, ...]
    road_lanes: tuple[tuple[int, ...], ...]
    next_lanes: tuple[tuple[int, ...], ...]
    connected: tuple[tuple[tuple[int, float], ...], ...]

    @property
    def num_lanes(self) -> int:
        return len(self.names)

    @property
    def roads(self) -> tuple[tuple[str, str], ...]:
        """(from, to) of every road, in graph order (a road's id is its index here)."""
        return tuple(dict.fromkeys((f, t) for f, t, _ in self.names))

    @property
    def graph(self) -> dict[str, tuple[str, ...]]:
        """{from node: its to nodes}, insertion-ordered as highway-env's graph."""
        graph: dict[str, tuple[str, ...]] = {}
        for f, t in self.roads:
            graph[f] = (*graph.get(f, ()), t)
        return graph

    def lane_id(self, index: LaneIndex) -> int:
        """Global lane id of highway-env's (from, to, id)."""
        return self.names.index((index[0], index[1], int(index[2])))


class RoadNetwork:
    """highway-env's graph {from: {to: [lanes]}}, insertion-ordered.

    Source: highway_env/road/road.py::RoadNetwork
    """

    def __init__(self):
        self.graph: dict[str, dict[str, list]] = {}

    def add_lane(self, _from: str, _to: str, lane) -> None:
        self.graph.setdefault(_from, {}).setdefault(_to, []).append(lane)

    def get_lane(self, index: LaneIndex):
        _from, _to, _id = index
        lanes = self.graph[_from][_to]
        return lanes[0] if _id is None and len(lanes) == 1 else lanes[_id]

    def lanes(self) -> list[tuple[LaneIndex, object]]:
        """(index, lane) of every lane in graph iteration order."""
        return [((f, t, i), lane) for f, tos in self.graph.items() for t, lanes in tos.items()
                for i, lane in enumerate(lanes)]  # fmt: skip

    def spec(self) -> RoadSpec:
        """The static topology (see `RoadSpec`)."""
        indexed = self.lanes()
        names = tuple(index for index, _ in indexed)
        ids = {index: k for k, index in enumerate(names)}
        left, right, road_lanes, next_lanes, connected = [], [], [], [], []
        for (f, t, i), lane in indexed:
            count = len(self.graph[f][t])
            left.append(ids[(f, t, i - 1)] if i > 0 else -1)
            right.append(ids[(f, t, i + 1)] if i < count - 1 else -1)
            road_lanes.append(tuple(ids[(f, t, k)] for k in range(count)))
            candidates = []
            for x, lanes in self.graph.get(t, {}).items():
                if len(lanes) == count:
                    candidates.append(ids[(t, x, i)])
                else:
                    candidates.extend(ids[(t, x, k)] for k in range(len(lanes)))
            next_lanes.append(tuple(candidates))
            search = [(ids[(f, t, i)], 0.0)]
            for x, lanes in self.graph.get(t, {}).items():
                if lanes:
                    search.append((ids[(t, x, i if i < len(lanes) else 0)], float(lane.length)))
            for g, tos in self.graph.items():
                if f in tos and tos[f]:
                    k = i if i < len(tos[f]) else 0
                    search.append((ids[(g, f, k)], -float(tos[f][k].length)))
            connected.append(tuple(search))
        return RoadSpec(
            names=names,
            line_types=tuple(tuple(int(x) for x in lane.line_types) for _, lane in indexed),
            left=tuple(left),
            right=tuple(right),
            road_lanes=tuple(road_lanes),
            next_lanes=tuple(next_lanes),
            connected=tuple(connected),
        )

    def table(self, dtype) -> LaneTable:
        """The lanes as a `LaneTable` of `dtype` floats."""
        return table_from_rows([lane.row() for _, lane in self.lanes()], dtype)


def straight_road_network(lanes=4, start=0.0, length=10000.0, angle=0.0, speed_limit=30.0,
                          nodes_str=None, net=None) -> RoadNetwork:  # fmt: skip
    """Source: highway_env/road/road.py::RoadNetwork.straight_road_network."""
    net = net or RoadNetwork()
    nodes_str = nodes_str or ("0", "1")
    for lane in range(lanes):
        origin = np.array([start, lane * DEFAULT_WIDTH])
        end = np.array([start + length, lane * DEFAULT_WIDTH])
        rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
        origin = rotation @ origin
        end = rotation @ end
        line_types = [
            CONTINUOUS_LINE if lane == 0 else STRIPED,
            CONTINUOUS_LINE if lane == lanes - 1 else NONE,
        ]
        net.add_lane(*nodes_str, StraightLane(origin, end, line_types=line_types,
                                              speed_limit=speed_limit))  # fmt: skip
    return net

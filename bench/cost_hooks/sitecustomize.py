"""Timing hooks for ``bench/cost_account.py --timed``: active only where EGESO_COST_ACCOUNT names a
folder (the bench puts this folder on PYTHONPATH for the processes of one bringup).

Every subscription and timer callback, every ``Publisher.publish`` and the functions named in
EGESO_COST_FUNCTIONS (``module:Class.method``, comma-separated) are wrapped to add up their wall
time and calls, and to keep each item's longest call and its calls longer than
EGESO_COST_LONG seconds (default 0.3 ms: in real time a call that long on the loop thread is
most of a 1 kHz period). The callbacks and timers longer than that are also kept with their
start, and in real time the pairs of plant ticks 1.9 periods or more apart (a missed period),
to lay the one against the other. Each process writes what it has to ``<folder>/<pid>.json``
twice a second (the runner ends processes with ``os._exit``, so there is no exit hook to rely
on). Times are inclusive: a callback's time contains what it publishes and the functions it
calls.
"""

from __future__ import annotations

import os

if os.environ.get("EGESO_COST_ACCOUNT"):
    import gc
    import importlib
    import json
    import sys
    import threading
    import time

    import rclpy.node
    import rclpy.publisher

    _FOLDER = os.environ["EGESO_COST_ACCOUNT"]
    _TOTALS: dict[str, list[float]] = {}  # item -> [seconds, calls, longest, long calls]
    _LONG = float(os.environ.get("EGESO_COST_LONG", "0.0003"))
    _clock = time.perf_counter

    #: Callbacks and timers longer than _LONG: (start, seconds, item), the latest kept.
    _LONG_CALLS: list[tuple[float, float, str]] = []
    #: Real time: (start of a plant tick, start of the next) where the two lie 1.9 periods or more
    #: apart: a tick that came a period late or more (a missed period).
    _GAPS: list[tuple[float, float]] = []
    _last_tick = [0.0]
    PLANT_TICK = "timer plant_simulator realtime_tick every"

    def _add_outer(item: str, start: float, seconds: float) -> None:
        """A callback or timer: also its long calls, and the plant's tick gaps."""
        _add(item, seconds)
        if seconds > _LONG:
            _LONG_CALLS.append((start, seconds, item))
        if item.startswith(PLANT_TICK):
            if _last_tick[0] and start - _last_tick[0] >= 1.9e-3:
                _GAPS.append((_last_tick[0], start))
            _last_tick[0] = start

    def _add(item: str, seconds: float) -> None:
        entry = _TOTALS.get(item)
        if entry is None:
            _TOTALS[item] = [seconds, 1, seconds, int(seconds > _LONG)]
        else:
            entry[0] += seconds
            entry[1] += 1
            if seconds > entry[2]:
                entry[2] = seconds
            if seconds > _LONG:
                entry[3] += 1

    def _timed(function, item: str, outer: bool = False):  # type: ignore[no-untyped-def]
        def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
            start = _clock()
            try:
                return function(*args, **kwargs)
            finally:
                if outer:
                    _add_outer(item, start, _clock() - start)
                else:
                    _add(item, _clock() - start)

        return wrapper

    _subscribe = rclpy.node.Node.create_subscription
    _timer = rclpy.node.Node.create_timer
    _publish = rclpy.publisher.Publisher.publish

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):  # type: ignore[no-untyped-def]
        item = f"callback {self.get_name()} <- {topic}"
        return _subscribe(self, msg_type, topic, _timed(callback, item, True), *args, **kwargs)

    def create_timer(self, period, callback, *args, **kwargs):  # type: ignore[no-untyped-def]
        item = f"timer {self.get_name()} {getattr(callback, '__name__', '?')} every {period:g} s"
        return _timer(self, period, _timed(callback, item, True), *args, **kwargs)

    def publish(self, msg):  # type: ignore[no-untyped-def]
        start = _clock()
        try:
            return _publish(self, msg)
        finally:
            _add(f"publish {self.topic_name}", _clock() - start)

    rclpy.node.Node.create_subscription = create_subscription
    rclpy.node.Node.create_timer = create_timer
    rclpy.publisher.Publisher.publish = publish
    for spec in filter(None, os.environ.get("EGESO_COST_FUNCTIONS", "").split(",")):
        module_name, _, attribute = spec.partition(":")
        owner_name, _, name = attribute.rpartition(".")
        module = importlib.import_module(module_name)
        owner = getattr(module, owner_name) if owner_name else module
        setattr(owner, name, _timed(getattr(owner, name), f"function {attribute}"))

    def _dump() -> None:
        """Twice a second: the totals (small) anew, and the long calls and gaps since the last
        dump appended (dumping all of them each time held the GIL for milliseconds, and the
        loop thread waited: the hooks' own missed periods)."""
        path = os.path.join(_FOLDER, f"{os.getpid()}.json")
        timeline = open(os.path.join(_FOLDER, f"{os.getpid()}.timeline.jsonl"), "a")
        written = [0, 0]
        while True:
            time.sleep(0.5)
            with open(path + ".tmp", "w") as f:
                # list() of the items is one step under the GIL: safe beside the loop thread.
                json.dump({"argv": sys.argv, "totals": dict(list(_TOTALS.items()))}, f)
            os.replace(path + ".tmp", path)
            calls, gaps = _LONG_CALLS[written[0] :], _GAPS[written[1] :]
            written[0] += len(calls)
            written[1] += len(gaps)
            if calls or gaps:
                timeline.write(json.dumps({"long_calls": calls, "gaps": gaps}) + "\n")
                timeline.flush()

    _gc_start = [0.0]

    def _on_gc(phase: str, info: dict[str, int]) -> None:
        """Garbage collections: a long one is laid against the gaps like a long callback."""
        if phase == "start":
            _gc_start[0] = _clock()
            return
        seconds = _clock() - _gc_start[0]
        item = f"gc generation {info.get('generation')}"
        _add(item, seconds)
        # Unreachable objects it freed (cycles: garbage only the collector frees), in the
        # "seconds" field of an item of its own.
        collected = _TOTALS.setdefault(f"{item}: objects freed", [0, 0, 0, 0])
        collected[0] += info.get("collected", 0)
        collected[1] += 1
        if seconds > _LONG:
            _LONG_CALLS.append((_gc_start[0], seconds, item))

    gc.callbacks.append(_on_gc)
    threading.Thread(target=_dump, name="cost_account_dump", daemon=True).start()

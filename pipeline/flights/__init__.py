"""Real flights: a pilot's onboard video and telemetry become FG-EQA episodes.

``fgeqa import flights FLIGHTS.yaml --out RUN`` reads a flights file (``config``), parses each
flight's telemetry by format (``srt`` for DJI sidecars of both families, ``ulog`` for PX4 logs,
``csv`` for anything else), converts it to the toolkit's world frame and resamples it to the
video's 10 Hz frames (``align``), and writes each flight as a unit of the run folder in the very
layout the five stages write (``importer``), so review, publish, export and training read real
episodes as they read simulated ones. ``fixtures`` makes such flights from the project's own
simulation, for tests, the README's example and the import benchmark.
"""

SCENE_PREFIX = "real-"     # a flight ID is the unit "real-ID/t0": its items' ids start with this

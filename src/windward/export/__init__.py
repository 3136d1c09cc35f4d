"""Run-directory exports that robotics tools open: an MCAP log and an HTML replay.

:func:`write_mcap` writes ``log.mcap`` for Foxglove (Foxglove's own schemas,
simulated time); :func:`write_replay_html` writes ``replay.html``, one
self-contained page (data and code inline) that plays the mission in any
browser. :mod:`windward.export.run_dir` writes a whole run directory (the records,
the figures, the GIF and these two) in parallel workers when cores are spare. All
read a duck-typed ``windward.sim.mission.MissionResult``: this package sits above
the figures and never imports the simulator.
"""

from windward.export.html import REPLAY_ROOT_ID, write_replay_html
from windward.export.mcap import TOPICS, write_mcap

__all__ = ["write_mcap", "write_replay_html", "TOPICS", "REPLAY_ROOT_ID"]

"""Vehicle-side daemon (``visc edge``): sources, recorder, spool, deleter, uploader, telemetry.

Each daemon is one small module with a ``step()`` that does one unit of work and returns what
happened; :func:`edge_agent.loop.run_loop` runs steps, sleeping and backing off, until told to
stop, and :class:`edge_agent.agent.EdgeAgent` lists every daemon in one table.

* :mod:`edge_agent.sources` — :class:`~edge_agent.sources.ReplaySource` (MCAP files, re-timed
  or not), :class:`~edge_agent.sources.SimSource` (a ``sim`` drive played as live).
* :mod:`edge_agent.recorder` — segments rotated by duration, crash-safe; :func:`recover`.
* :mod:`edge_agent.spool` / :mod:`edge_agent.state` — the spool layout and each log's JSON
  state sidecar (:class:`~edge_agent.state.SpoolLogState`, schema version 1).
* :mod:`edge_agent.deleter` — the disk quota and the eviction policy.
* :mod:`edge_agent.uploader` — chunks in a window, resume from the server's status, commit;
  :mod:`edge_agent.ingest_client` speaks ``shared.protocol``; :mod:`edge_agent.bandwidth` caps.
* :mod:`edge_agent.telemetry` — liveliness and telemetry under ``visc/v1/fleet/{vehicle}/``.
* :mod:`edge_agent.settings` — the ``edge`` settings section.
"""

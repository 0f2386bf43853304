"""The process framework: every shapeform process runs on it (DESIGN.md §2, §4).

Above the wire contract (``protocols``: messages, keys, codec) and below the processes:

* ``runtime.config`` — ``BusConfig`` (environment, flags, zenoh config, zenohd file);
* ``runtime.security`` — usrpwd credentials and the ACL generated from a scenario;
* ``runtime.bus`` — sessions, publishers, receivers, liveliness;
* ``runtime.lifecycle`` — the stop flag, signals, presence, clocks;
* ``runtime.process`` — the one process skeleton: ``BusProcess``, ``serve``, ``serve_many``;
* ``runtime.ticking`` — ``TickProcess``: the tick clock (lockstep, realtime) and the waits;
* ``runtime.snapshot`` — what a restarted process resumes from;
* ``runtime.logs`` — logging, configured once, never blocking on stderr;
* ``runtime.errors`` — ``BusError`` and its subclasses.

Import the submodules directly; this package imports nothing.
"""

__all__: list[str] = []

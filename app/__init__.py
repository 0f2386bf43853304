"""The application layer: plan and run a fleet, watch it, analyse a run (DESIGN.md §4).

Above the processes (it starts them as children and observes the bus), below the two thin
faces, the CLI (``shapeform.commands``) and the Python API (``shapeform.api``), which both
call it with typed options. Modules: ``launcher`` (children, logs, stop by PID),
``observer`` (the launcher's own bus client), ``terminal`` and ``progress`` (what the
operator sees), ``secure`` and ``tls`` (credentials and certificates of a run),
``reference`` (the in-process reference run), ``flights`` (what vehicles did),
``report`` (metrics in words), ``compose`` (docker-compose files), ``analysis`` (a
recorded run).

Import the submodules directly; this package imports nothing.
"""

__all__: list[str] = []

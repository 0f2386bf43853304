"""The wire contract of shapeform (DESIGN.md §2): no numerics, only msgspec, zenoh, stdlib.

Modules:

* ``protocols.messages`` — one frozen msgspec struct per message, JSON Schemas.
* ``protocols.keys`` — every key expression, parsed back with its type and sender.
* ``protocols.codec`` — ``encode``, ``Stamper`` (headers), ``Inbox`` (decode-and-validate).
* ``protocols.config`` — ``BusConfig`` (env, flags, zenoh config, zenohd file).
* ``protocols.security`` — usrpwd credentials and the ACL generated from a scenario.
* ``protocols.bus`` — sessions, publishers, receivers, liveliness (re-exports config).
* ``protocols.errors`` — ``ProtocolError`` and its ValueError subclasses.

Import the submodules directly; this package imports nothing so that ``protocols.messages``
stays usable without loading zenoh.
"""

__all__: list[str] = []

"""The wire contract of shapeform (DESIGN.md §2): every byte on the bus is defined here.

Modules:

* ``protocols.messages`` — one frozen msgspec struct per message, JSON Schemas;
* ``protocols.keys`` — every key expression, parsed back with its type and sender;
* ``protocols.codec`` — ``encode``, ``Stamper`` (headers), ``Inbox`` (decode-and-validate);
* ``protocols.vocabulary`` — each mode, enum and limit, once;
* ``protocols.errors`` — ``ProtocolError`` and its ValueError subclasses.

Nothing here opens a session (that is ``runtime``); only msgspec and the standard library.
Import the submodules directly; this package imports nothing.
"""

__all__: list[str] = []

"""Tests of protocols/: the wire contract and the Zenoh bus layer."""

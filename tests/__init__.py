"""Test suite of shapeform (tests/ mirrors the packages)."""

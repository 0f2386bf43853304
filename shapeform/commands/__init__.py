"""shapeform/commands."""

"""Agents and the nbt-bench command line."""

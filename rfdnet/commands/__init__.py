"""Thin drivers of the `rfdnet` commands: each checks its inputs, calls the library, writes its outputs."""

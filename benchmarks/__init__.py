"""Benchmarks of jaxglove against peer implementations.

``python -m benchmarks.run [--suite train,infer,plant,sweep,sysid] [--quick] --json OUT.json``;
each suite is a module ``benchmarks/<suite>.py`` exposing ``run(quick: bool) -> list[dict]`` of rows
``{name, device, jaxglove_s, peer, peer_s, ratio}`` with ``ratio = peer_s / jaxglove_s``.
"""

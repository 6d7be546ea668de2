"""The package's node executables: name, module and node class of each (what setup.py installs).

Plain data with no imports, so setup.py reads it (``runpy.run_path``) before anything is installed, and
composed runs find each node class here instead of deriving it from the name.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["NODE_EXECUTABLES", "NodeEntry", "node_entry"]


class NodeEntry(NamedTuple):
    """One executable: ``name`` runs ``module:main``, which spins one ``module.node_class``."""

    name: str
    module: str
    node_class: str


NODE_EXECUTABLES: tuple[NodeEntry, ...] = (
    NodeEntry("plant_node", "surge_sil.nodes.plant_node", "PlantNode"),
    NodeEntry("wave_node", "surge_sil.nodes.wave_node", "WaveNode"),
    NodeEntry("sensor_node", "surge_sil.nodes.sensor_node", "SensorNode"),
    NodeEntry("reference_node", "surge_sil.nodes.reference_node", "ReferenceNode"),
    NodeEntry("controller_node", "surge_sil.nodes.controller_node", "ControllerNode"),
    NodeEntry("recorder_node", "surge_sil.nodes.recorder_node", "RecorderNode"),
    NodeEntry("replay_node", "surge_sil.nodes.replay_node", "ReplayNode"),
)


def node_entry(name: str) -> NodeEntry:
    """The entry of executable ``name``; KeyError naming the known ones."""
    for entry in NODE_EXECUTABLES:
        if entry.name == name:
            return entry
    raise KeyError(f"no node executable '{name}'; known: {', '.join(e.name for e in NODE_EXECUTABLES)}")

"""Name lookups of an exported model folder (``model.json`` + the compiled model), shared by every task.

Units: SI (m, s, rad). Frame: Badin (+x posterior, +y subject's right, +z superior).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from converter.errors import InputError
from converter.sim.forward import ModelHandle

#: Template tongue nodes used as tongue markers: three on the tongue blade and three on the tongue
#: centre (midline and about +-7 mm), on the dorsal surface under the hard palate, as in the thesis's
#: protrusion experiment (Tang 2017, §5.2.1, Fig. 5.5). Registration keeps the template's node
#: numbering, so the same ids exist in subject models.
TONGUE_BLADE_NODES = (912, 317, 730)
TONGUE_CENTRE_NODES = (869, 143, 556)
#: Jaw markers of model.json (the three jaw tracking markers of §5.2.1).
JAW_MARKERS = ("lowerincisor", "lbite", "rbite")
HYOID_MARKERS = ("hyoidRef",)


@dataclass
class ModelInfo(ModelHandle):
    """A model folder's ``model.json`` index resolved against its compiled ``MjModel``
    (the simulator's :class:`~converter.sim.forward.ModelHandle` plus the folder and task helpers)."""

    folder: Path = Path(".")

    # -- markers ---------------------------------------------------------------------------------
    def site_for(self, name: str) -> str:
        """MuJoCo site of a marker: a ``model.json`` marker name, a tongue node (``tongue:912``) or a site name."""
        markers = self.index.get("markers", {})
        if name in markers:
            return markers[name]
        if ":" in name:
            flex, node = name.split(":", 1)
            site = self.index.get("flexes", {}).get(flex, {}).get("node_sites", {}).get(node)
            if site is not None:
                return site
        if name in self.site_id:
            return name
        known = ", ".join(list(markers)[:8])
        raise InputError(f"'{name}' is not a marker of {self.folder} (model.json markers: {known}, ...; "
                         "or a flex node as 'tongue:<node>', or a MuJoCo site name)")

    def site_ids(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        return np.array([self.site_id[self.site_for(n)] for n in names], dtype=int)

    def tongue_node_markers(self, nodes: tuple[int, ...]) -> list[str]:
        """``tongue:<node>`` names of those ``nodes`` the model has (nodes pinned to bone have no site)."""
        sites = self.index.get("flexes", {}).get("tongue", {}).get("node_sites", {})
        return [f"tongue:{n}" for n in nodes if str(n) in sites]

    @property
    def has_tongue(self) -> bool:
        return "tongue" in self.index.get("flexes", {})

    def default_markers(self) -> list[str]:
        """Jaw markers, the hyoid reference and (with a tongue) the six §5.2.1 tongue nodes."""
        markers = self.index.get("markers", {})
        names = [n for n in JAW_MARKERS + HYOID_MARKERS if n in markers]
        if self.has_tongue:
            names += self.tongue_node_markers(TONGUE_BLADE_NODES + TONGUE_CENTRE_NODES)
        return names

    # -- muscles and joints ----------------------------------------------------------------------
    @property
    def muscle_names(self) -> list[str]:
        return list(self.index.get("muscles", {}))

    def muscle_actuators(self, muscle: str) -> list[int]:
        return [self.actuator_id[a] for a in self.index["muscles"][muscle]["actuators"]]

    def muscle_matrix(self) -> np.ndarray:
        """(n_muscles, nu) 0/1 matrix summing actuator quantities into muscles."""
        mat = np.zeros((len(self.muscle_names), self.model.nu))
        for i, name in enumerate(self.muscle_names):
            mat[i, self.muscle_actuators(name)] = 1.0
        return mat

    def joint_qpos_adr(self, group: str) -> np.ndarray:
        """qpos addresses of a ``model.json`` joint group (e.g. ``jaw``); empty if the model lacks it."""
        names = self.index.get("joints", {}).get(group, [])
        return np.array([self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n)]
                         for n in names], dtype=int)

    def joint_names(self, group: str) -> list[str]:
        return list(self.index.get("joints", {}).get(group, []))

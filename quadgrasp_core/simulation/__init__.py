"""
Physics check of planned grasps in MuJoCo (no ROS).

A planned grasp (position, rotation with columns gripper x, y, z, opening width, all in the
mesh frame, metres) is executed on a free object by a simulated parallel gripper: approach,
close with a given grip force, lift against gravity, hold, shake; it succeeds when the object
stays put in the hand (``protocol.py``, ``results.py``). Its mass properties are the
planner's (``quadgrasp_core.mass``). The object collides as convex pieces
(CoACD, cached on disk: ``convex.py``); the pads are soft-finger contacts whose stiffness
follows the gripper's Winkler modulus (``model.py``). docs/simulation.md describes the model,
the protocol and the validation against closed forms.

Importing this package does not import MuJoCo or CoACD; they are imported when a simulator
is built. Entry points::

    from quadgrasp_core.simulation import simulate_grasp, GraspSimulator, Protocol
"""

from quadgrasp_core.mass import box_inertia
from quadgrasp_core.mass import DEFAULT_DENSITY
from quadgrasp_core.mass import mass_properties
from quadgrasp_core.mass import MassProperties
from quadgrasp_core.simulation.convex import CoacdParams
from quadgrasp_core.simulation.convex import convex_pieces
from quadgrasp_core.simulation.protocol import GRAVITY_DIRECTIONS
from quadgrasp_core.simulation.protocol import Protocol
from quadgrasp_core.simulation.results import REASONS
from quadgrasp_core.simulation.results import SimulationResult
from quadgrasp_core.simulation.results import TrialResult
from quadgrasp_core.simulation.simulator import DEFAULT_GRIP_FORCE
from quadgrasp_core.simulation.simulator import DEFAULT_TORSIONAL_LENGTH
from quadgrasp_core.simulation.simulator import GraspSimulator
from quadgrasp_core.simulation.simulator import simulate_grasp
from quadgrasp_core.simulation.simulator import simulate_grasps

__all__ = [
    'CoacdParams', 'convex_pieces', 'box_inertia', 'DEFAULT_DENSITY', 'mass_properties',
    'MassProperties', 'GRAVITY_DIRECTIONS', 'Protocol', 'REASONS', 'SimulationResult',
    'TrialResult', 'DEFAULT_GRIP_FORCE', 'DEFAULT_TORSIONAL_LENGTH', 'GraspSimulator',
    'simulate_grasp', 'simulate_grasps',
]

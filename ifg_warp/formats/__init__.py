"""Grasp files of other tools: DexGraspBench's input format and Get a Grip's grasp config dicts."""

from .dexgraspbench import (MENAGERIE_JOINT_ORDER, from_dexgraspbench, load_dexgraspbench, save_dexgraspbench,
                            to_dexgraspbench)
from .get_a_grip import (GET_A_GRIP_LEAP_JOINT_ORDER, from_get_a_grip, get_a_grip_filename, load_get_a_grip,
                         parse_get_a_grip_filename, save_get_a_grip, to_get_a_grip)

__all__ = ["MENAGERIE_JOINT_ORDER", "from_dexgraspbench", "load_dexgraspbench", "save_dexgraspbench", "to_dexgraspbench",
           "GET_A_GRIP_LEAP_JOINT_ORDER", "from_get_a_grip", "get_a_grip_filename", "load_get_a_grip",
           "parse_get_a_grip_filename", "save_get_a_grip", "to_get_a_grip"]

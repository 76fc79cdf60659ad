"""The synthetic inspection site: structures, concrete texture, defects with their ground truth.

texture (the concrete) and defects (kinds, shapes, coverage) -> placement (where defects go) -> scene
(:class:`World`: the site and how it looks) ; ground_truth (the JSON file of the defects).
"""

from skynet.world.defects import DefectKind, DefectSpec, TrueDefect
from skynet.world.ground_truth import GROUND_TRUTH_VERSION, load_ground_truth, save_ground_truth
from skynet.world.scene import World
from skynet.world.texture import TEXEL_M, TILE_PX, concrete_tile, mipmaps

__all__ = ["GROUND_TRUTH_VERSION", "TEXEL_M", "TILE_PX", "DefectKind", "DefectSpec", "TrueDefect", "World",
           "concrete_tile", "load_ground_truth", "mipmaps", "save_ground_truth"]

"""The synthetic inspection site the SITL camera renders: :mod:`skynet.world`, shared with the agent's
simulated companion camera (the same world, the same seed, the same defects)."""

from skynet.world import (GROUND_TRUTH_VERSION, TEXEL_M, TILE_PX, DefectKind, DefectSpec, TrueDefect, World,
                          concrete_tile, load_ground_truth, mipmaps, save_ground_truth)

__all__ = ["GROUND_TRUTH_VERSION", "TEXEL_M", "TILE_PX", "DefectKind", "DefectSpec", "TrueDefect", "World",
           "concrete_tile", "load_ground_truth", "mipmaps", "save_ground_truth"]

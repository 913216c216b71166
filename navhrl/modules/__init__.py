"""Reusable numerical modules: SFA, ICA, GWR, pixel PCA, ideal place cells, the place cells' local
and diffused codes, the place filter, topological maps (usable outside the pipeline)."""

from navhrl.modules.coded_map import CodedMap
from navhrl.modules.diffused_code import DiffusedCode
from navhrl.modules.gwr import GWR
from navhrl.modules.hierarchical_sfa import RATLAB_LAYERS, HierarchicalSFA, LayerSpec
from navhrl.modules.ica import ICA, amari_index
from navhrl.modules.ideal_place_cells import IdealPlaceCells
from navhrl.modules.local_code import LocalCode
from navhrl.modules.pixel_pca import PixelPCA
from navhrl.modules.place_filter import PlaceFilter
from navhrl.modules.qnets import H_DQN, L_DQN, FlatDQN, Standardize
from navhrl.modules.quadratic import QuadraticExpansion
from navhrl.modules.sfa import SFA
from navhrl.modules.topological_map import TopologicalMap

__all__ = [
    "CodedMap",
    "DiffusedCode",
    "GWR",
    "H_DQN",
    "L_DQN",
    "FlatDQN",
    "Standardize",
    "ICA",
    "IdealPlaceCells",
    "LocalCode",
    "PixelPCA",
    "PlaceFilter",
    "RATLAB_LAYERS",
    "SFA",
    "HierarchicalSFA",
    "LayerSpec",
    "QuadraticExpansion",
    "TopologicalMap",
    "amari_index",
]

"""Datasets: protocols on the simulated plants, windows and normalisation, file import and export."""

from jaxglove.data.csvio import export_csv, import_csv
from jaxglove.data.dataset import SPLITS, Dataset, Trial, load, save

__all__ = ["SPLITS", "Dataset", "Trial", "export_csv", "import_csv", "load", "save"]

"""On-disk point-cloud data set (``load_split``/``write_split``), its clean-up, the capture
importer, the datamodule and toy data."""

from tdcr_mdn.data.split import FORMAT_VERSION, DataFormatError, DataSplit, load_split, write_split

__all__ = ["FORMAT_VERSION", "DataFormatError", "DataSplit", "load_split", "write_split"]

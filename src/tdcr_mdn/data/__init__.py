"""On-disk point-cloud data set (``load_split``/``write_split``) and the capture importer."""

from tdcr_mdn.data.split import FORMAT_VERSION, DataFormatError, DataSplit, load_split, write_split

__all__ = ["FORMAT_VERSION", "DataFormatError", "DataSplit", "load_split", "write_split"]

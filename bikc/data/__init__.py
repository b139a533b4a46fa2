"""Episode shards (webdataset), the demonstration recorder, ALOHA HDF5 import/export."""

"""Recording I/O: the MCAP contract (:mod:`.schema`), writer, robust reader, tabular import."""

"""The log stage: the channel model (``channels``), the MCAP writer and reader (``runlog``)."""

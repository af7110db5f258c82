"""rafnn-pd: an example rafnn controller plug-in (a PD law)."""

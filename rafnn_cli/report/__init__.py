"""The report stage: the pipeline file, figures, the block diagram, the sample-rate study, the
tuning-folder reader and the page build (``build``)."""

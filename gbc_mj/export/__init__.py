"""Export stage: the GBC standard data file (write and read) and the trackers' formats (mjlab, isaaclab-amp, csv)."""

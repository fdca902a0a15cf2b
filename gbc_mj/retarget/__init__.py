"""retarget stage."""

# TrainConfig.epochs' default, kept here so `gbc-mj train --help` can state it without importing torch.
DEFAULT_EPOCHS = 50

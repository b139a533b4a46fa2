"""Models: encoders, networks, generative heads and the LightningModules that glue them."""

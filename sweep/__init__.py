"""`python -m sweep`: Hydra configs → Ray-sharded planning → map. Importing this package pulls no Hydra."""

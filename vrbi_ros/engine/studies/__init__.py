"""Studies built on the engine: the bridge under ground motion, simulations, maps."""

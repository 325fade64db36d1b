"""Live view: a Foxglove WebSocket bridge (foxglove-sdk) for the contract's topics."""

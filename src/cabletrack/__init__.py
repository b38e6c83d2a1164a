"""cabletrack: tracking system of a cable-suspended solar receiver."""
__version__ = "0.1.0"

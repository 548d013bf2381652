"""Data shipped with the iCub environment (``icub_demonstrations.npz``)."""

"""gpbal: Gaussian-process-based control of underactuated balance robots.

Implements Chen, Yi & Song, "Gaussian-Process-Based Control of Underactuated Balance Robots With
Guaranteed Performance" as a batched PyTorch codebase. See README.md for the map from the paper to code.
"""

__version__ = "0.1.0"

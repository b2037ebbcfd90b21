"""The PyBullet simulation of a Pioneer in a map, and the P2OS emulator served from it."""

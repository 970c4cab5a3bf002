"""Small helpers shared by every layer (no physics, no RL)."""

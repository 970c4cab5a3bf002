"""The colours both renderers paint with, so a ball keeps its colour from 2D frames to 3D ones."""

BACKGROUND = (18, 24, 38)
WATER = (64, 148, 230)
WALL = (90, 96, 110)
BALL_COLOURS = (
    (235, 87, 70), (250, 200, 60), (120, 200, 90), (200, 120, 230), (250, 140, 40), (90, 220, 210),
    (240, 110, 170), (170, 170, 60), (150, 110, 80), (80, 120, 250), (230, 230, 120), (160, 60, 60),
)


def ball_colour(k: int) -> tuple[int, int, int]:
    """The colour of ball slot ``k`` (the palette repeats after 12 slots)."""
    return BALL_COLOURS[k % len(BALL_COLOURS)]

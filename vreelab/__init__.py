"""vreelab: a research toolkit for low-cost hybrid motion capture on a VR climbing wall."""

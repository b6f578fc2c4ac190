"""Frame and sample sources: image files so far (cameras, recordings and the simulator later)."""

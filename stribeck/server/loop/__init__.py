"""The loop: its process, its thread, its pacing and its training job."""

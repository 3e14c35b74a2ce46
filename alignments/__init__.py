"""The shipped task-ID alignment files, installed as the data package ``salctl._alignments``
(see salctl/alignments.py)."""

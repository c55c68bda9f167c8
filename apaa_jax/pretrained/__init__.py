"""Trained weights shipped with the package (``generalist/``: ``POLICIES["learned"]``)."""

"""Trained weights shipped with the package (``generalist/``: ``POLICIES["learned"]``;
``generalist_v1/``: ``POLICIES["learned-v1"]``)."""

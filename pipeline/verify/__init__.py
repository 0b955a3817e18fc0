"""The verification stage: re-trace the exported part and check it is printable."""

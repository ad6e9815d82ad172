"""The segmentation: a label map with undo, and the classical tools and separation that edit it."""

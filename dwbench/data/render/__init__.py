"""A ray-cast mannequin in a room, seen through a real camera: the images the ``render:`` 2D sources detect on."""

"""The default colours of the world (DESIGN.md contract), RGB: what the renderer draws and
what the vision stage looks for in our logs."""

CONTRACT_RGB: dict[str, tuple[int, int, int]] = {
    "ball": (255, 128, 0),
    "goal": (30, 60, 230),
    "shooter": (230, 0, 230),
    "passer": (0, 220, 220),
    "field": (40, 140, 40),
    "wall": (255, 255, 255),
}

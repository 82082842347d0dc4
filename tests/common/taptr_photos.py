"""Stand-ins for photographs: smooth random images."""

import numpy as np
from PIL import Image

SIZES = (640, 480, 400)


def smooth_noise_photos(directory, seed, name):
    """Three square PNG files DIRECTORY/NAME-0.png ... of SIZES pixels (seeds seed, seed + 1, ...):
    random noise at 1/8 of the size, enlarged bicubically. Smooth, with gradients of a few grey
    levels per pixel, so that half a pixel is visible in the colour. Returns their paths."""
    paths = []
    for i, size in enumerate(SIZES):
        rng = np.random.default_rng(seed + i)
        small = rng.integers(0, 256, size=(size // 8, size // 8, 3), dtype=np.uint8)
        path = directory / f"{name}-{i}.png"
        Image.fromarray(small).resize((size, size), Image.BICUBIC).save(path)
        paths.append(path)
    return paths

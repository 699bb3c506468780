"""Python client of relightd (relight.v1): scenes, uploads, lights, frames and masks as numpy.

    import relight_client
    with relight_client.Client("127.0.0.1:50051") as c:
        image = c.render("teapot", ref="ref0")          # H x W x 3 uint8, sRGB
        c.move_light("teapot", "light0", (1.0, 2.0, 3.0))
"""
from .client import (Client, RelightError, StreamFrame, ViewStream, camera_dict, camera_proto,
                     directional_light, frame_image, point_light, sphere_light, spot_light)
from . import relight_pb2 as pb

__all__ = [
    "Client", "RelightError", "StreamFrame", "ViewStream", "camera_dict", "camera_proto",
    "directional_light", "frame_image", "point_light", "sphere_light", "spot_light", "pb"
]
__version__ = "0.1.0"

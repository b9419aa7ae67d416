from ._native import Matches as Matches
from ._native import Model as Model
from ._native import __version__ as __version__
from ._native import read_cloud as read_cloud
from ._native import read_image as read_image

__all__ = ["Model", "Matches", "read_image", "read_cloud", "__version__"]

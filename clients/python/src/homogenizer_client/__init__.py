"""Python client of the homogenizer job service.

    from homogenizer_client import Client, job_from_meshio, result_to_meshio
"""

from .client import TERMINAL, Client, EventCallback
from .errors import ApiError, FieldProblem, HomogenizerError, JobFailed, ServerUnreachable
from .mesh import job_from_meshio, result_to_meshio

__all__ = [
    "TERMINAL",
    "ApiError",
    "Client",
    "EventCallback",
    "FieldProblem",
    "HomogenizerError",
    "JobFailed",
    "ServerUnreachable",
    "job_from_meshio",
    "result_to_meshio",
]
__version__ = "0.1.0"

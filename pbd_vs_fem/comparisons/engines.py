"""Where `reproduction` finds the engines until it imports `measures.engines` itself."""

from .measures.engines import *  # noqa: F401,F403

"""The five stages, in the paper's order; each reads the records of the one before."""
from .endpoints import Endpoints
from .initial_views import InitialViews
from .qa import QAAnnotation
from .trajectories import Trajectories
from .visibility import VisibilityFilter

STAGES = [InitialViews(), VisibilityFilter(), Endpoints(), Trajectories(), QAAnnotation()]

from ..platforms import register_backend
from .ati_netft import NetFTClient
from .errors import PeerRestartedError, ProtocolError, StaleReadingError, TransportError
from .irep_udp import IrepUdpBackend, irep_udp_factory
from .timebase import PeerClock
register_backend("irep_udp", irep_udp_factory)

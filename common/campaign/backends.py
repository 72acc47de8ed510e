"""Which declaration each backend has (`spec.BackendSpec`), so that nothing else asks
which backend a campaign has: the loader, the jobs, the pins and the engine's admission
read the declaration (`spec_of`).
"""

from __future__ import annotations

from cornerfarm.common.campaign import rcss_spec, synthetic_spec
from cornerfarm.common.campaign.model import Backend
from cornerfarm.common.campaign.spec import BackendSpec

SPECS: dict[Backend, BackendSpec] = {
    Backend.SYNTHETIC: synthetic_spec.SPEC,
    Backend.RCSS: rcss_spec.SPEC,
}


def spec_of(backend: Backend) -> BackendSpec:
    """The declaration of `backend`."""
    return SPECS[Backend(backend)]

"""Where and as whom to deploy: the gateway target and the error of a missing setting.

Kept apart from :mod:`tasks.deploy.publish` (which loads the policy datasets, xarray and the
catalog) so that the CLI's settings (``flows.settings``) can name a gateway on a drifter's
install, where none of the shore's libraries is present.
"""

from __future__ import annotations

from dataclasses import dataclass


class DeployConfigError(ValueError):
    """The gateway, token or key is not configured (the message names the setting)."""


@dataclass(frozen=True)
class GatewayTarget:
    url: str
    token: str

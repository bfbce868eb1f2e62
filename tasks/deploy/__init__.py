"""Deployment of policies to the fleet: pack the day's policy datasets into signed policy files,
keep the fleet's TUF repository (``tuf_repo``), publish the set with its assignment on the gateway
(``publish``), and register what was published (``register``)."""

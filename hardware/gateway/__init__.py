"""The shore gateway: the one HTTP service between the daily flow and the fleet.

It lives in ``hardware/`` because it speaks the drifter protocol (manifest, content-addressed
policy download, log-chunk upload) that ``hardware/agent.py`` speaks from the other end; one
package owns both ends of the wire format, as ``hardware/policy_file.py`` does for the file.

Both ends: ``schemas`` (the protocol's pydantic messages) and ``client`` (its URL paths and the
typed httpx client the agent, deploy and collect use) need only httpx and pydantic, so the
drifter imports them. The server side (FastAPI, SQLAlchemy, Alembic) never runs on a drifter:
``models`` (SQLAlchemy 2 tables), ``db`` (engine, SQLite WAL, Alembic ``upgrade head``), ``auth``
(tokens), ``limits`` (streamed body cap, rate limits), ``chunks`` (checking an uploaded log chunk
line by line), ``deps`` (settings, sessions, who is asking), ``routes/`` (one module per
resource), ``app`` (``create_app``: the routers together), ``server`` (uvicorn), ``admin`` (the
``driftnav fleet`` operations on the database), ``loopback`` (a whole fleet link on 127.0.0.1).
"""

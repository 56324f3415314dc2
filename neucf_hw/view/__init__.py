"""The live view: watch a run in a browser while it plays (README, "Watching live").

hub.py (latest-value slots the control loop writes), observer.py (what the runner publishes),
live_world.py (pacing and camera frames), ticks.py (the page's messages), server.py (Starlette
app on uvicorn), auth.py (token, same origin), actions.py (Stop, scene edits), static/ (the page).
"""

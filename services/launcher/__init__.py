"""``stare run``: a router and one OS process per pipeline node, supervised.

`run` starts the router and the nodes and restarts what dies (`Launcher`, `launch`);
`supervise` holds the restart and hang rules, `watch` the heartbeat and recording
watchers, `report` the end-of-run report of what was lost, and `readback` the recorder
accounting taken from its files when its final counts never came.
"""

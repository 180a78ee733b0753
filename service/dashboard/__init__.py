"""The live dashboard: a read-only web page of what the service hears, believes and does.

``aural-servo dashboard`` runs ``app.run_dashboard``: a Zenoh session subscribed to the
service's status, the base state, the twist and the liveliness tokens feeds ``feed.Feed``,
which ``server.DashboardServer`` pushes to every open page as server-sent events. The page
(``static/``) draws with uPlot (vendored, MIT, ``static/vendor/``) and canvases; no build step,
nothing fetched from the network.
"""

"""``skynet view``: a live operator node of the mesh (the gcs role).

It watches the site (states, statuses, detections, link reports,
liveliness), serves a Foxglove live connection (view.foxglove_live) and a
built-in web page (view.web, view/page.html), and sends operator commands
on the UAVs' cmd queryables. Like the process packages it imports only the
core (skynet/).
"""

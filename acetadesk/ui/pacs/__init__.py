"""The window's PACS features (Qt): the "From PACS" dialog, the PACS settings, the listener's service.

The dialog has a Received tab; the service keeps the listener running while the window is open.
The network work itself is `acetadesk.pacs` (no Qt); these only show it and run it off the UI
thread.
"""

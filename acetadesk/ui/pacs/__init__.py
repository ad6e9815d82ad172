"""The window's PACS features (Qt): the "From PACS" dialog, its Received tab, the PACS settings, and
the service that keeps the listener running while the window is open. The network work itself is
`acetadesk.pacs` (no Qt); these only show it and run it off the UI thread.
"""

"""DICOM networking without Qt, on pynetdicom: the PACS nodes, query/retrieve and the listener.

nodes.py (settings: the PACS nodes and our own AE, a JSON file in the user's settings folder),
tls.py (DICOM TLS contexts), association.py (one association: contexts, one-sentence errors,
cancel), query.py (C-ECHO, C-FIND with a limit), store.py (writes received images: one folder per
series, owner-only, a disk cap), retrieve.py (C-GET and C-MOVE with progress, cancel and resume),
listener.py (the Storage SCP), find_scp.py (C-FIND over what was received), cache.py (where
received and retrieved series live; deleting a patient's images).
"""

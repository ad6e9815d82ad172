"""A case on disk: one folder `NAME.acetacase/` holding everything one patient's model needs.

Layout::

    case.json             manifest: CT reference, threshold, filter parameters, models, estimates,
                          jobs, the per-step record, the edit history's descriptions, view state
    segmentation.npz      the mask (bit-packed) and the undo history (each edit's XOR patch)
    ct.nrrd               a de-identified copy of the CT, only when its path would reveal identity
    models/*.stl|*.vtp    the shell, the segmented model, the open outer surface
    gcode/*.gcode         sliced jobs

Every file is written to a temporary name, fsynced and moved into place, the manifest last, so a crash
mid-save leaves the previous save readable. De-identified by default: the patient's name, ID and
dates are written only when the caller asks (`include_patient=True`); a CT path that names the
patient is replaced by an embedded copy of the CT.

Modules: `manifest` (Case, CtReference, StepRecord), `identity` (de-identification),
`segmentation_file` (the mask and its history), `store` (save and open), `recovery` (autosave and
crash recovery). Every file is written through `acetadesk.base.files_atomic`.
"""

from acetadesk.case.identity import (
    case_folder_name,
    default_label,
    identity_tokens,
    path_reveals_identity,
    patient_fields,
)
from acetadesk.case.manifest import (
    CASE_SUFFIX,
    EMBEDDED_CT,
    MANIFEST,
    SCHEMA,
    SEGMENTATION,
    Case,
    CtReference,
    StepRecord,
    now_iso,
)
from acetadesk.case.recovery import (
    Recovery,
    SessionLock,
    autosave_folder,
    autosave_root,
    dismiss_recovery,
    recoverable_sessions,
)
from acetadesk.case.segmentation_file import SavedSegmentation, read_segmentation, write_segmentation
from acetadesk.case.store import MODEL_FILES, OpenedCase, case_label_of, copy_file_into, open_case, save_case

__all__ = [
    "CASE_SUFFIX",
    "EMBEDDED_CT",
    "MANIFEST",
    "MODEL_FILES",
    "SCHEMA",
    "SEGMENTATION",
    "Case",
    "CtReference",
    "OpenedCase",
    "Recovery",
    "SavedSegmentation",
    "SessionLock",
    "StepRecord",
    "autosave_folder",
    "autosave_root",
    "case_folder_name",
    "case_label_of",
    "copy_file_into",
    "default_label",
    "dismiss_recovery",
    "identity_tokens",
    "now_iso",
    "open_case",
    "path_reveals_identity",
    "patient_fields",
    "read_segmentation",
    "recoverable_sessions",
    "save_case",
    "write_segmentation",
]

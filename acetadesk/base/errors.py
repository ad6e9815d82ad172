"""User-facing exception types: each message says what went wrong and what to do."""


class AcetaDeskError(Exception):
    """Base class for errors a user can cause; the CLI and UI show the message as one line."""


class LoadError(AcetaDeskError):
    """A CT could not be read or was refused (broken file, unusable series)."""


class ExportError(AcetaDeskError):
    """A volume or series could not be written (unsupported format, folder missing or in use)."""


class SegmentationError(AcetaDeskError):
    """A segmentation edit could not be applied (empty result, bad region, ...)."""


class FilterError(AcetaDeskError):
    """The surface filter cannot run on this input or with these parameters."""


class MeshError(AcetaDeskError):
    """A mesh is unusable (empty, not closed, unreadable file)."""


class PrintingError(AcetaDeskError):
    """Slicing or printing failed (engine missing, model does not fit, printer error)."""


class ValidationError(AcetaDeskError):
    """A printed model could not be validated against the plan."""


class Cancelled(AcetaDeskError):
    """The user cancelled a long task; nothing was changed."""


class CaseError(AcetaDeskError):
    """A saved case could not be written, read or matched to its CT."""


class PacsError(AcetaDeskError):
    """A DICOM network operation failed (node unreachable, AE title refused, retrieve broken off)."""

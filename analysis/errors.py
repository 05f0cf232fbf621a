"""The one error hierarchy of the analysis.

Every failure a user can cause (a file we cannot read, a cloud that is not a polygonal
tower, parameters that contradict the data) raises a subclass of :class:`HBIMError`. Its
``code`` is stable (the service maps it to a job status and a problem response) and its
message says what to change. Anything else escaping the analysis is a bug.
"""

from __future__ import annotations


class HBIMError(Exception):
    """Base class: something about the input prevents the analysis."""

    code = "hbim_error"

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class InputError(HBIMError):
    """The input (file or parameters) is unusable as given: the message names what to change
    in the file or the parameters."""

    code = "bad_input"


class UnsupportedFormatError(InputError):
    """No reader accepts the file's content (sniffed from its first bytes, not its name).

    The readers take LAS/LAZ/COPC, E57, PLY, PCD and XYZ-like text; convert anything else,
    or export the cloud again from the software that made it.
    """

    code = "unsupported_format"


class CorruptFileError(InputError):
    """The file claims a format but its content is damaged or truncated; the message names the
    header field that lies, or where the data stops."""

    code = "corrupt_file"


class EmptyCloudError(InputError):
    """The file is readable but holds no usable (finite) point."""

    code = "empty_cloud"


class TooManyPointsError(InputError):
    """The file holds (or its header announces) more points than one analysis may take.

    Thin the cloud (a 1 cm voxel filter keeps every detail the analysis can use) or split it;
    a service's operator sets the limit (HBIM_MAX_POINTS).
    """

    code = "too_many_points"


class ParameterError(InputError):
    """An analysis parameter is out of range or contradicts the data (heights outside the
    cloud's, a CRS PROJ does not know)."""

    code = "bad_parameter"


class NotATowerError(HBIMError):
    """The cloud is readable, but is not a tower with a regular polygonal cross-section."""

    code = "not_a_tower"


class TooFewPointsError(NotATowerError):
    """Too few points to fit a wall, a section or a segment: the message names the segment or
    the step, and the count it found."""

    code = "too_few_points"


class SceneError(NotATowerError):
    """The cloud holds a tower, but as a small part of a scene (a town block, a hill with
    its neighbours).

    Give ``roi``, the tower's centre and a radius, so that the rest is left out first.
    """

    code = "needs_roi"


class HiddenWallsError(TooFewPointsError):
    """Too many walls of a segment are unseen to imply the rest from the regular polygon
    (spec 20: at least ceil(N/2) + 1 walls measured or partial); the message names them."""

    code = "walls_unseen"


class PairError(InputError):
    """Two analyses cannot be compared: their walls agree with no rigid motion (scans of two
    towers, or one analysis failed), or too few walls are measured in both. The message gives
    the residual and the worst wall."""

    code = "bad_pair"

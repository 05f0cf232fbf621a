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
    """The input (file or parameters) is unusable as given."""

    code = "bad_input"


class UnsupportedFormatError(InputError):
    """No reader accepts the file's content."""

    code = "unsupported_format"


class CorruptFileError(InputError):
    """The file claims a format but its content is damaged or truncated."""

    code = "corrupt_file"


class EmptyCloudError(InputError):
    """The file is readable but holds no usable (finite) point."""

    code = "empty_cloud"


class TooManyPointsError(InputError):
    """The file holds (or its header announces) more points than one analysis may take."""

    code = "too_many_points"


class ParameterError(InputError):
    """An analysis parameter is out of range or contradicts the data."""

    code = "bad_parameter"


class NotATowerError(HBIMError):
    """The cloud is readable, but is not a tower with a regular polygonal cross-section."""

    code = "not_a_tower"


class TooFewPointsError(NotATowerError):
    """Too few points to fit a wall, a section or a segment."""

    code = "too_few_points"


class SceneError(NotATowerError):
    """The cloud holds a tower, but as a small part of a scene: a region of interest is needed."""

    code = "needs_roi"


class HiddenWallsError(TooFewPointsError):
    """Too many walls of a segment are unseen to imply the rest from the regular polygon."""

    code = "walls_unseen"

"""The digging plant's config: Drake's own ``MultibodyPlantConfig`` plus the scene directives.

The scene's plant settings are the fields of
:class:`pydrake.multibody.plant.MultibodyPlantConfig` (``AddMultibodyPlant`` takes
it as it is), with the digging scene's own defaults (:data:`DEFAULT_PLANT`: 5 ms,
SAP, hydroelastic with fallback) instead of Drake's (1 ms, lagged).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydrake.multibody.plant import MultibodyPlantConfig

from dsrl_drake.core.config import ConfigError

__all__ = ["CONTACT_APPROXIMATIONS", "CONTACT_MODELS", "DEFAULT_PLANT", "PlantConfig"]

CONTACT_MODELS = ("hydroelastic_with_fallback", "hydroelastic", "point")
CONTACT_APPROXIMATIONS = ("sap", "lagged", "similar", "tamsi")


def _default_plant() -> MultibodyPlantConfig:
    # The digging plant differs from MultibodyPlantConfig's defaults (time_step 1 ms,
    # "lagged"): 5 ms, SAP; the other fields keep Drake's defaults.
    return MultibodyPlantConfig(time_step=0.005, contact_model="hydroelastic_with_fallback",
                                discrete_contact_approximation="sap")


#: The digging plant's ``MultibodyPlantConfig`` (5 ms step, SAP, hydroelastic with fallback).
DEFAULT_PLANT = _default_plant()


class PlantConfig:
    """The plant: Drake's own :class:`pydrake.multibody.plant.MultibodyPlantConfig` + the scene.

    In YAML the ``plant:`` section is flat: any ``MultibodyPlantConfig`` field
    (``time_step``, ``contact_model``, ``discrete_contact_approximation``,
    ``penetration_allowance``, ``stiction_tolerance``, ...) plus ``directives``.
    Unset fields take :data:`DEFAULT_PLANT` (``time_step`` 5 ms = the controller,
    policy and integrator period ``dt``; ``discrete_contact_approximation`` SAP;
    ``contact_model`` hydroelastic with fallback), not ``MultibodyPlantConfig()``'s
    defaults (1 ms, lagged). The ``MultibodyPlantConfig`` fields read (and write)
    through: ``cfg.plant.time_step``.

    Attributes
    ----------
    multibody : MultibodyPlantConfig
        What ``AddMultibodyPlant`` gets.
    directives : str
        Model directives of the fixed scene (default ``diagrams/digging.dmd.yaml``).
    """

    def __init__(self, multibody: MultibodyPlantConfig | None = None,
                 directives: str = "diagrams/digging.dmd.yaml", **fields: Any) -> None:
        mb = _default_plant() if multibody is None else multibody
        for k, v in fields.items():
            if k not in _MBP_FIELDS:
                raise TypeError(f"PlantConfig: unknown field {k!r}")
            setattr(mb, k, v)
        object.__setattr__(self, "multibody", mb)
        object.__setattr__(self, "directives", directives)

    def __getattr__(self, name: str) -> Any:          # time_step, contact_model, ...
        if name in _MBP_FIELDS and "multibody" in self.__dict__:
            return getattr(self.__dict__["multibody"], name)
        raise AttributeError(f"PlantConfig has no attribute {name!r}")

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _MBP_FIELDS:
            setattr(self.multibody, name, value)
        elif name in ("multibody", "directives"):
            object.__setattr__(self, name, value)
        else:
            raise AttributeError(f"PlantConfig has no field {name!r}")

    def __reduce__(self):                             # MultibodyPlantConfig does not pickle
        return (_plant_from_dict, (self.to_dict(),))

    def __deepcopy__(self, memo: dict) -> PlantConfig:
        return _plant_from_dict(self.to_dict())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PlantConfig) and self.to_dict() == other.to_dict()

    def __repr__(self) -> str:
        return f"PlantConfig({self.multibody!r}, directives={self.directives!r})"

    def to_dict(self) -> dict[str, Any]:
        """The flat YAML mapping (every ``MultibodyPlantConfig`` field + ``directives``)."""
        d = {k: getattr(self.multibody, k) for k in _MBP_FIELDS}
        d["directives"] = self.directives
        return d

    @classmethod
    def from_mapping(cls, data: Any, where: str = "plant") -> PlantConfig:
        """Typed load of the flat mapping (``ConfigError`` naming the key path)."""
        import yaml
        from pydrake.common.yaml import yaml_load_typed

        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
        data = dict(data)
        directives = data.pop("directives", "diagrams/digging.dmd.yaml")
        if not isinstance(directives, str):
            raise ConfigError(f"{where}.directives: expected a string, got {directives!r}")
        unknown = sorted(set(data) - set(_MBP_FIELDS))
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: "
                              f"{sorted([*_MBP_FIELDS, 'directives'])}")
        try:
            mb = yaml_load_typed(schema=MultibodyPlantConfig, data=yaml.safe_dump(data),
                                 defaults=_default_plant())
        except (RuntimeError, ValueError, TypeError) as exc:
            raise ConfigError(f"{where}: {exc}") from None
        return cls(mb, directives)


_MBP_FIELDS = tuple(f.name for f in MultibodyPlantConfig.__fields__)


def _plant_from_dict(d: Mapping[str, Any]) -> PlantConfig:
    return PlantConfig.from_mapping(d)

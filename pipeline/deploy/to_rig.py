"""A verified bundle's controller onto the rig (``rigtwin deploy``).

Contract: :func:`deploy_to_rig` verifies the bundle (:func:`~pipeline.deploy.bundle.verify_bundle`:
the manifest and every file's sha256, nothing executed), picks the controller (``controller``, else
the bundle's only one, else ``lqi`` when shipped; one the bundle does not ship — refused at the
deploy stage, or never designed — is a :class:`~pipeline.deploy.bundle.BundleError` with the reason),
checks its image file against the manifest's digest and size, and refuses it when the figures it was
accepted on miss ``thresholds`` (:func:`~pipeline.deploy.bundle.meets_thresholds`) unless ``force``:
then the image is uploaded with its FORCED header flag set, which the device stores and reports
(ParamStatus.flags), so a recording of the forced controller says so. The upload and read-back are
:func:`pipeline.rig.upload.upload` (chunked, CRC-checked, acknowledged; the device checks the whole
image before it switches; an interrupted or refused upload leaves it running its previous
controller). Returns :class:`Deployed`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.deploy.bundle import BundleError, meets_thresholds, verify_bundle

__all__ = ["Deployed", "deploy_to_rig", "choose_controller"]


@dataclass(frozen=True)
class Deployed:
    """What went onto the device: the controller, its image's digest and size, whether it was forced
    past the thresholds (and the figures checked), and the upload's read-back."""

    bundle: Path
    controller: str
    digest: str
    bytes: int
    forced: bool
    figures: str
    meets: bool
    upload: Any


def choose_controller(manifest: dict[str, Any], controller: str | None, where: str) -> str:
    """The controller to deploy (module docstring)."""
    shipped = list(manifest.get("controllers") or [])
    refused = manifest.get("refused") or {}
    if controller is None:
        if len(shipped) == 1:
            return shipped[0]
        if "lqi" in shipped:
            return "lqi"
        raise BundleError(f"{where}: controllers: expected --controller, one of {shipped}")
    if controller not in shipped:
        why = f" (not shipped: {refused[controller]})" if controller in refused else ""
        raise BundleError(f"{where}: controller {controller!r}: expected one the bundle ships, {shipped}{why}")
    return controller


def deploy_to_rig(bundle: str | Path, port: str, *, thresholds: Any, controller: str | None = None,
                  force: bool = False, baud: int = 921_600,
                  progress: Callable[[int, int], None] | None = None) -> Deployed:
    """Upload ``bundle``'s controller to the device at ``port`` (module docstring)."""
    from pipeline.control.image import FORCED, image_info, with_flags
    from pipeline.rig.upload import upload

    bundle = Path(bundle)
    manifest = verify_bundle(bundle)
    where = str(bundle / "manifest.json")
    name = choose_controller(manifest, controller, where)
    entry = (manifest.get("images") or {}).get(name)
    if not isinstance(entry, dict) or "file" not in entry:
        raise BundleError(f"{where}: images.{name}: expected the controller's image (a bundle without images: rebuild it with make repro)")
    image_path = bundle / str(entry["file"])
    blob = image_path.read_bytes()
    info = image_info(blob, str(image_path))
    if info["digest"] != entry.get("digest") or len(blob) != entry.get("bytes"):
        raise BundleError(f"{image_path}: digest: expected {entry.get('digest')} ({entry.get('bytes')} bytes, the "
                          f"manifest's), got {info['digest']} ({len(blob)} bytes)")
    if info["controller"] != name:
        raise BundleError(f"{image_path}: controller: expected {name!r}, got {info['controller']!r}")
    meets, figures = meets_thresholds(manifest, name, thresholds)
    if not meets and not force:
        raise BundleError(f"{where}: {name}: the figures it was accepted on miss the thresholds ({figures}); "
                          "--force deploys it anyway and the device records that it was forced")
    forced = not meets
    if forced:
        blob = with_flags(blob, info["flags"] | FORCED)
    res = upload(port, blob, kind=1, expect_digest=info["digest"], baud=baud, progress=progress)
    return Deployed(bundle=bundle, controller=name, digest=info["digest"], bytes=len(blob), forced=forced,
                    figures=figures, meets=meets, upload=res)

"""The viewer's settings (``pickbus view --help``; ``pickbus config view`` shows the effective ones)."""

from __future__ import annotations

import dataclasses

from pickbus.settings import ServiceSettings, setting

__all__ = ["ViewSettings"]


@dataclasses.dataclass(frozen=True)
class ViewSettings(ServiceSettings):
    """port/host: the WebSocket server's (127.0.0.1 by default: it has no authentication). Rates are
    per camera or arm and bus second (0 = every one)."""

    port: int = setting(8765, "WebSocket port (0 = any free one)", env="PICKBUS_VIEW_PORT", low=0, high=65535,
                        group="view")
    host: str = setting("127.0.0.1", "address to bind (this machine only by default)", env="PICKBUS_VIEW_HOST",
                        group="view")
    world: str | None = setting(None, "world config YAML (robot bases, block size; default the packaged challenge "
                                "world)", env="PICKBUS_WORLD", group="view")
    image_hz: float = setting(10.0, "camera images per camera and bus second (0 = every image)",
                              env="PICKBUS_VIEW_IMAGE_HZ", low=0.0, group="view")
    tf_hz: float = setting(30.0, "arm link frames per arm and bus second (0 = all)", low=0.0, group="view")
    jpeg_quality: int = setting(70, "JPEG quality of the forwarded images", low=1, high=100, group="view")

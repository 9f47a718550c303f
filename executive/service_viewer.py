"""Rerun's web viewer beside the operator service: where it is served, and where it reads the
running session's recording."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RerunViewer:
    """Rerun's web viewer, served by the SDK next to the service, and where it reads the
    running session's recording (a gRPC server bound to ``grpc_host``)."""

    web_port: int
    grpc_port: int
    grpc_host: str = "127.0.0.1"
    page_host: str = "127.0.0.1"

    @property
    def url(self) -> str:
        from urllib.parse import quote

        data = f"rerun+http://{self.grpc_host}:{self.grpc_port}/proxy"
        return f"http://{self.page_host}:{self.web_port}/?url={quote(data, safe='')}"


def start_rerun_viewer(web_port: int = 9090, grpc_port: int = 9876,
                       page_host: str = "127.0.0.1") -> RerunViewer:
    """Serve Rerun's web viewer (bundled with rerun-sdk: works offline) on ``web_port``; each
    session's recording is served on ``grpc_port`` of this machine's loopback only, as the
    viewer's data carries no token."""
    import rerun as rr

    rr.serve_web_viewer(web_port=web_port, open_browser=False)
    return RerunViewer(web_port=web_port, grpc_port=grpc_port, page_host=page_host)


__all__ = ["RerunViewer", "start_rerun_viewer"]

"""FastAPI dependencies as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from ..config import Settings
from ..store.queue import Queue


async def get_queue(request: Request) -> Queue:  # async: no threadpool hop
    return request.app.state.queue


async def get_app_settings(request: Request) -> Settings:
    return request.app.state.settings


QueueDep = Annotated[Queue, Depends(get_queue)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]

"""Router for phone (being written)."""

from __future__ import annotations

from fastapi import APIRouter

router = APIRouter()

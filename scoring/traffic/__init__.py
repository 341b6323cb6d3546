"""Background traffic that reacts to the plan: NAVSIM v2.2's IDM traffic agents."""

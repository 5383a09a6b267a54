"""cdpr_ws_viz: the viser browser viewer of cdpr_ws (installed from the viz/ folder)."""

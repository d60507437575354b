# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader node-group builders: one module per group family, one builder per group.

Group names carry a version (``"BumpKit POM v1"``); a builder reuses an
existing group of its name and revision and rebuilds an older one in place.
"""

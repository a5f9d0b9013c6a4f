"""The operator's view in a browser: live (node operator_view) and from bags (hexo-view BAG).

core.py      pure python: messages -> the page's state (ViewCore.snapshot), no rclpy
server.py    aiohttp HTTP + websocket server in a thread (ViewServer), loopback by default
bag_view.py  hexo-view: a bag in memory, a playback position, the same page with a time slider
static/      the page (index.html, app.js, style.css) and vendor/uPlot (MIT, see vendor/README.md)
The ROS node is hexo_motion/nodes/operator_view_node.py. See docs/operator_view.md.
"""

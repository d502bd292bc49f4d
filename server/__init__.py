"""The real-time server (loop thread, REST and websocket API): filled by the server issue."""

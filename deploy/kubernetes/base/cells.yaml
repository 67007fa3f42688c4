# The commissioned cell profiles (graspd cell init writes them), one key per cells/NAME.json;
# the server reloads them without a restart when the ConfigMap changes. Empty until you add
# yours: kubectl create configmap graspd-cells --from-file=cells/ --dry-run=client -o yaml | kubectl apply -f -
apiVersion: v1
kind: ConfigMap
metadata:
  name: graspd-cells
data: {}

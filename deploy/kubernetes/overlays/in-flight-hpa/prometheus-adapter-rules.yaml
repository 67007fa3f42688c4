# The Prometheus adapter's rule (its Helm chart's values: rules.custom) that serves
# graspd_in_flight as a per-pod custom metric; Prometheus scrapes the pods by their
# prometheus.io/* annotations. Not a Kubernetes resource: kustomize does not apply it.
rules:
  custom:
    - seriesQuery: 'graspd_in_flight{namespace!="",pod!=""}'
      resources:
        overrides:
          namespace: {resource: namespace}
          pod: {resource: pod}
      name:
        as: graspd_in_flight
      metricsQuery: 'avg_over_time(<<.Series>>{<<.LabelMatchers>>}[1m])'
